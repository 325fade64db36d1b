#!/usr/bin/env python3
"""Print the README's results table: every law on every scenario, offline, 40 s.

    .venv/bin/python scripts/results_table.py [--gains paper] [--duration 40]
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import sys

from rehab_closed_loop.loop import ClosedLoop
from rehab_config.schema import MODES, load_config

SCENARIOS = ('circle', 'mass_change', 'step')


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--gains', default='paper')
    parser.add_argument('--duration', type=float, default=40.0)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    print('| law | scenario | rms error [mrad] | max error [mrad] | torque range t>=1 s [N m] '
          '| saturated ticks | ‖Ŵ‖ final | stable |')
    print('|---|---|---|---|---|---|---|---|')
    for mode in MODES:
        for scenario in SCENARIOS:
            cfg = load_config(overrides={'/**': {'run': {
                'mode': mode, 'scenario': scenario, 'gains': args.gains,
                'duration_s': args.duration}}})
            _, s = ClosedLoop(cfg).run()
            rms = ', '.join(f'{1e3 * v:.2f}' for v in s['rms_error_rad'])
            mx = ', '.join(f'{1e3 * v:.2f}' for v in s['max_abs_error_rad'])
            tau = ', '.join(f'{lo:.1f}..{hi:.1f}'
                            for lo, hi in zip(s['torque_min_nm'], s['torque_max_nm'],
                                              strict=True))
            w = ', '.join(f'{v:.3f}' for v in s['weight_norm_final'])
            print(f'| {mode} | {scenario} | {rms} | {mx} | {tau} | {s["saturated_ticks"]} '
                  f'| {w} | {s["stable"]} |', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
