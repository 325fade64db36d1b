"""``bringup.py --plant canopen --emulate``: the emulated CiA 402 drives as one more process.

The emulator (rehab_canopen.emulator) stands where the drives stand: bringup starts it
before the nodes, with the same merged parameter file (seed, scenario, initial state),
waits for its ready line, and stops it after the robot side.  Its udp_multicast port is
taken from the domain id, so that two graphs on one host (two tests, two users) each
get their own bus.
"""
from __future__ import annotations

import time
from pathlib import Path

from rehab_bringup.supervisor import NodeSpec, Supervisor

__all__ = ['EMULATOR', 'bus_overrides', 'start_emulator']

EMULATOR = 'canopen_emulator'
READY = 'canopen emulator ready'
PORT_BASE = 43200
READY_TIMEOUT_S = 60.0


def bus_overrides(domain_id: int) -> dict:
    """The parameter tree's bus of this graph's emulated drives."""
    return {'plant': {'canopen': {'interface': 'udp_multicast', 'port': PORT_BASE + domain_id}}}


def start_emulator(supervisor: Supervisor, params_file: Path, run_dir: Path) -> None:
    """Start the emulated drives; return once they listen (their ready line)."""
    supervisor.start(NodeSpec(EMULATOR, 'rehab_canopen.emulator', [params_file], {},
                              may_exit=True))
    log = run_dir / f'{EMULATOR}.log'
    deadline = time.monotonic() + READY_TIMEOUT_S
    while READY not in (log.read_text(errors='replace') if log.exists() else ''):
        supervisor.check()                 # a dead emulator is named (NodeDied)
        if time.monotonic() > deadline:
            raise RuntimeError(f'the emulated drives did not start within '
                               f'{READY_TIMEOUT_S:g} s (see {log})')
        time.sleep(0.05)
