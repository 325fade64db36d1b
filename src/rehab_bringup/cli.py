"""Command-line flags shared by scripts/simulate.py and scripts/bringup.py."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rehab_config.errors import ConfigError
from rehab_config.schema import (
    DEFAULT_CONFIG_FILES,
    MODES,
    StackConfig,
    build_config,
    load_tree,
    merge_trees,
)

__all__ = ['add_run_arguments', 'config_from_args', 'write_summary_json', 'fail',
           'default_settle_s', 'settle_s', 'settle_note', 'add_settle_note']


def _default_text(default: str | None, key: str) -> str:
    if default is not None:
        return default
    return f'the config\'s run.{key}, with --clock wall run.wall_clock_{key}'


def add_run_arguments(parser: argparse.ArgumentParser, *, default_gains: str | None = 'paper',
                      default_network: str | None = 'paper') -> None:
    # a key of the config's laws table (checked with the config: a file may add laws)
    parser.add_argument('--mode', default='output_feedback',
                        help=f'a law of the laws table ({", ".join(MODES)}, ...)')
    parser.add_argument('--scenario', default='circle',
                        help='circle, mass_change or step (keys of config/scenarios.yaml)')
    parser.add_argument('--duration', type=float, default=40.0, metavar='S',
                        help='simulated seconds (default 40)')
    parser.add_argument('--gains', default=default_gains,
                        help='gain profile: paper or deployment (default '
                             f'{_default_text(default_gains, "gains")})')
    parser.add_argument('--network', default=default_network,
                        help='RBF network profile: paper or learning (keys of controller.nn '
                             f'in config/rehab.yaml; default '
                             f'{_default_text(default_network, "network")})')
    parser.add_argument('--seed', type=int, default=0, metavar='N')
    parser.add_argument('--force-noise-std', type=float, default=1.0, metavar='X',
                        help='std of the user-force noise d(t) [N]; 0 disables it')
    parser.add_argument('--position-noise-std', type=float, default=0.0, metavar='X',
                        help='std of the position-measurement noise [rad]')
    parser.add_argument('--latency-ms', type=float, default=0.0, metavar='X',
                        help='sensor-to-torque delay: tau(t_k) acts from t_k + X ms')
    parser.add_argument('--settle', type=float, default=None, metavar='S',
                        help='error metrics over t >= S (default min(5, duration/4))')
    parser.add_argument('--effects', default=None, metavar='SET',
                        help='with --plant mujoco: the non-ideal effects, ideal or realistic '
                             '(keys of plant.mujoco.effect_sets; default: the config\'s)')
    parser.add_argument('--config', type=Path, action='append', default=[], metavar='FILE',
                        help='extra ROS 2 parameter file layered over config/ (repeatable)')
    parser.add_argument('--summary-json', type=Path, metavar='PATH')


SETTLE_DEFAULT_S = 5.0


def default_settle_s(duration_s: float) -> float:
    """settle_s when --settle is not given: 5 s, or a quarter of a short run."""
    return min(SETTLE_DEFAULT_S, duration_s / 4.0)


def settle_s(args: argparse.Namespace) -> float:
    return float(args.settle) if args.settle is not None else default_settle_s(args.duration)


def settle_note(args: argparse.Namespace) -> str | None:
    """For the summary: why settle_s is not the 5 s default (None when it is, or given)."""
    if args.settle is not None or settle_s(args) == SETTLE_DEFAULT_S:
        return None
    return (f'settle_s = duration/4 = {settle_s(args):g} s for a --duration under '
            f'{4 * SETTLE_DEFAULT_S:g} s (--settle S to choose)')


def add_settle_note(summary: dict, args: argparse.Namespace) -> None:
    note = settle_note(args)
    if note is not None:
        summary['settle_note'] = note


def run_overrides(args: argparse.Namespace) -> dict:
    """The parameter-tree overrides that the command-line flags stand for."""
    run = {'mode': args.mode, 'scenario': args.scenario, 'network': args.network,
           'duration_s': float(args.duration),
           'settle_s': settle_s(args), 'latency_ms': float(args.latency_ms)}
    if args.gains is not None:
        run['gains'] = args.gains
    plant = {'seed': int(args.seed),
             'user_force': {'noise_std_n': float(args.force_noise_std)},
             'position_noise_std_rad': float(args.position_noise_std)}
    if getattr(args, 'effects', None) is not None:
        plant['mujoco'] = {'effects': args.effects}
    return {'/**': {'run': run}, 'plant': plant}


def config_from_args(args: argparse.Namespace) -> StackConfig:
    """Default files, then each --config file, then the flags; validated."""
    tree = load_tree([*DEFAULT_CONFIG_FILES, *args.config])
    tree = merge_trees(tree, run_overrides(args))
    return build_config(tree)


def write_summary_json(summary: dict, path: Path | None) -> None:
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary, indent=2) + '\n')


def fail(message: str, code: int = 2) -> None:
    """Print a one-line error for the user and exit non-zero."""
    print(f'error: {message}', file=sys.stderr)
    raise SystemExit(code)


def load_config_or_exit(args: argparse.Namespace) -> StackConfig:
    try:
        return config_from_args(args)
    except ConfigError as err:
        fail(f'invalid configuration: {err}')
        raise  # unreachable; keeps type checkers happy
