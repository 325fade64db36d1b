"""``bringup.py --live [PORT]``: the Foxglove live view as one more supervised process.

It is started after the graph and no node waits for it, so it is never on the control
path.  It has its own Supervisor: if it dies, bringup says so once and the run goes on
(a viewer must not stop the robot); at the end it is stopped with the others.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rehab_bringup.nodes import module_of
from rehab_bringup.supervisor import NodeDied, NodeSpec, Supervisor

__all__ = ['BringupLive', 'DEFAULT_PORT', 'DEFAULT_HOST']

NODE_NAME = 'live'
DEFAULT_HOST = '127.0.0.1'
DEFAULT_PORT = 8765


def _port(text: str) -> int:
    port = int(text)
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f'expected a TCP port 0..65535, got {port}')
    return port


class BringupLive:
    def __init__(self, host: str, port: int, params_file: Path, run_dir: Path, clock: str):
        self.host, self.port = host, port
        self.params_file, self.run_dir, self.clock = params_file, run_dir, clock
        self.supervisor: Supervisor | None = None
        self.died: str | None = None

    @staticmethod
    def add_argument(parser: argparse.ArgumentParser) -> None:
        parser.add_argument('--live', nargs='?', const=DEFAULT_PORT, default=None, type=_port,
                            metavar='PORT',
                            help='serve the topics to Foxglove on ws://HOST:PORT '
                                 f'(default port {DEFAULT_PORT})')
        parser.add_argument('--live-host', default=DEFAULT_HOST, metavar='HOST',
                            help=f'address the live view binds (default {DEFAULT_HOST}; '
                                 '0.0.0.0 opens it to the network)')

    @classmethod
    def from_args(cls, args, params_file: Path, run_dir: Path) -> BringupLive | None:
        if args.live is None:
            return None
        return cls(args.live_host, args.live, params_file, run_dir, args.clock)

    def start(self, env: dict[str, str]) -> None:
        self.supervisor = Supervisor(env, self.run_dir)
        self.supervisor.start(NodeSpec(NODE_NAME, module_of(NODE_NAME), [self.params_file], {
            'runtime.host': self.host, 'runtime.port': str(self.port),
            'runtime.clock': self.clock, 'use_sim_time': 'false', 'runtime.autostart': 'false'}))
        print(f'bringup: live view on ws://{self.host}:{self.port} (Foxglove: Open connection '
              f'> Foxglove WebSocket)', flush=True)

    def check(self) -> None:
        if self.supervisor is None or self.died is not None:
            return
        try:
            self.supervisor.check()
        except NodeDied as err:
            self.died = str(err)
            print(f'\nbringup: warning: live view stopped ({err}); the run goes on',
                  file=sys.stderr, flush=True)

    def stop(self) -> dict[str, int]:
        if self.supervisor is None:
            return {}
        codes = self.supervisor.stop(timeout_s=10.0)
        return {} if self.died else codes
