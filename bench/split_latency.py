#!/usr/bin/env python3
"""Robot PC / control PC split with emulated link delay: where the deployment gains stop holding.

    sudo .venv/bin/python bench/split_latency.py --latency-ms 0 2 4 6 8

Runs the split of tests/test_split_hosts.py (two network namespaces on a veth pair;
the plant as robot PC, bringup --plant external as control PC) once per emulated
delay.  tc netem is not available in this kernel, so the delay is the graph's own
latency emulation (``run.latency_ms`` in the plant: each command acts that much
later).  Prints, per delay: the plant's measured sample-to-command latency across the
link (p50 / p99), commands answered, rms and max error, and whether the run stayed
stable.  Record ``uptime`` with the figures: the machine is shared.
"""
from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

from rehab_bringup.netns import TwoHosts, netns_unavailable, run_split


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--latency-ms', type=float, nargs='+', default=[0, 2, 4, 6, 8])
    parser.add_argument('--duration', type=float, default=6.0)
    parser.add_argument('--domain-id', type=int, default=197)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    why = netns_unavailable()
    if why:
        print(f'split_latency: cannot run: {why}')
        return 2
    print(f'load: {os.getloadavg()}')
    print('| emulated delay [ms] | link+compute latency p50 / p99 [ms] | commands / ticks '
          '| rms error [mrad] | max error [mrad] | stable | exit |')
    print('|---|---|---|---|---|---|---|')
    with tempfile.TemporaryDirectory(prefix='split_latency_') as tmp:
        for latency in args.latency_ms:
            with TwoHosts('rehab-safety-') as hosts:
                r = run_split(hosts, Path(tmp) / f'{latency:g}', args.domain_id,
                              args.duration, latency)
            s, p = r['summary'], r['plant']
            if s is None or p is None:
                print(f'| {latency:g} | no summary (see logs) | | | | | {r["returncode"]} |')
                continue
            lat = p['latency_ms']
            rms = '/'.join(f'{v * 1e3:.1f}' for v in s['rms_error_rad'])
            mx = '/'.join(f'{v * 1e3:.1f}' for v in s['max_abs_error_rad'])
            print(f"| {latency:g} | {lat['p50']:.2f} / {lat['p99']:.2f} | "
                  f"{p['commands_received']} / {p['ticks_completed']} | {rms} | {mx} | "
                  f"{s['stable']} | {r['returncode']} |", flush=True)
    print(f'load: {os.getloadavg()}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
