"""The python-can bus of ``plant.canopen``, for the backend and the emulated drives."""
from __future__ import annotations

import can
import can.interfaces.udp_multicast  # noqa: F401  (python-can registers it on import)
import canopen

__all__ = ['add_drive', 'open_bus']


def open_bus(params) -> can.BusABC:
    """The bus of rehab_config.schema.CanopenParams: ``socketcan`` on ``can0`` on a robot
    PC; ``udp_multicast`` (group ``channel``, UDP ``port``) between processes here."""
    if params.interface == 'udp_multicast':
        # classic CAN frames only, as on the drives' bus
        return can.Bus(interface='udp_multicast', channel=params.channel, port=params.port,
                       fd=False)
    return can.Bus(interface=params.interface, channel=params.channel)


def add_drive(network: canopen.Network, node_id: int, od, sdo_wait_s: float):
    """A remote node on ``network`` whose SDO client waits ``sdo_wait_s`` for an answer
    (canopen's default, 0.3 s, is short for a drive, or an emulator on a loaded host)."""
    node = network.add_node(node_id, od)
    node.sdo.RESPONSE_TIMEOUT = sdo_wait_s
    return node
