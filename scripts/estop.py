#!/usr/bin/env python3
"""The operator console: the e-stop and the state of every node of a running graph.

    python scripts/estop.py engage            # stop the arm now (latched)
    python scripts/estop.py reset             # release it (each node allows it at rest)
    python scripts/estop.py resume            # release the arm held after an outage
    python scripts/estop.py status            # lifecycle state and safety of every node

It joins the graph's domain (``--domain-id``, default $ROS_DOMAIN_ID or 42, as
bringup) with discovery on this host (``--open-discovery`` for a graph on other
hosts).  Exit code 0 when the request reached a node, 1 when none answered.
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import os
import sys

from rehab_bringup.supervisor import graph_environment


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('action', choices=('engage', 'reset', 'resume', 'status'))
    parser.add_argument('--domain-id', type=int, default=None, metavar='N',
                        help='ROS_DOMAIN_ID of the graph (default: $ROS_DOMAIN_ID or 42)')
    parser.add_argument('--open-discovery', action='store_true',
                        help='find nodes on other hosts too (the graph ran with it)')
    parser.add_argument('--wait', type=float, default=2.0, metavar='S',
                        help='discovery time before giving up [s]')
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    domain = args.domain_id if args.domain_id is not None else int(
        os.environ.get('ROS_DOMAIN_ID', '42'))
    os.environ.update(graph_environment(domain, localhost_only=not args.open_discovery))
    import rclpy

    from rehab_bringup import console
    rclpy.init()
    node = rclpy.create_node('rehab_console')
    try:
        if args.action == 'engage':
            readers = console.engage(node, args.wait,
                                     lambda: print('e-stop sent', flush=True))
            print(f'read by {", ".join(readers) or "no node"}')
            return 0 if readers else 1
        if args.action in ('reset', 'resume'):
            answers = getattr(console, args.action)(node, args.wait)
            for service, answer in answers.items():
                print(f'{service}: {answer}')
            if not answers:
                print(f'no node offers {"reset_estop" if args.action == "reset" else "resume"} '
                      f'in this domain')
            return 0 if answers else 1
        nodes = console.status(node, args.wait)
        for name, info in nodes.items():
            print(f'{name:<12} {info["state"]:<12} {info["safety"]}')
        if not nodes:
            print(f'no managed node in domain {domain}')
        return 0 if nodes else 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
