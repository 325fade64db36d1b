"""The python-can bus of ``plant.canopen``, for the backend and the emulated drives."""
from __future__ import annotations

import can
import can.interfaces.udp_multicast  # noqa: F401  (python-can registers it on import)

__all__ = ['open_bus']


def open_bus(params) -> can.BusABC:
    """The bus of rehab_config.schema.CanopenParams: ``socketcan`` on ``can0`` on a robot
    PC; ``udp_multicast`` (group ``channel``, UDP ``port``) between processes here."""
    if params.interface == 'udp_multicast':
        # classic CAN frames only, as on the drives' bus
        return can.Bus(interface='udp_multicast', channel=params.channel, port=params.port,
                       fd=False)
    return can.Bus(interface=params.interface, channel=params.channel)
