"""Command-line flags shared by scripts/simulate.py and scripts/bringup.py."""
from __future__ import annotations

import argparse
import functools
import json
import sys
from pathlib import Path

from rehab_config.errors import ConfigError
from rehab_config.schema import (
    DEFAULT_CONFIG_FILES,
    MODES,
    SHARED,
    StackConfig,
    build_config,
    load_tree,
    merge_trees,
    set_in_tree,
)

__all__ = ['add_run_arguments', 'config_from_args', 'config_tree', 'write_summary_json', 'fail',
           'default_settle_s', 'settle_note', 'add_settle_note', 'load_config_or_exit']


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The run flags.  None of them has a default of its own: a flag the user did not
    type leaves the value of config/ and the --config files (config_tree)."""
    # a key of the config's laws table (checked with the config: a file may add laws)
    parser.add_argument('--mode', default=None,
                        help=f"a law of the laws table ({', '.join(MODES)}, ...; default: "
                             "the config's run.mode)")
    parser.add_argument('--scenario', default=None,
                        help='circle, mass_change or step (keys of config/scenarios.yaml; '
                             "default: the config's run.scenario)")
    parser.add_argument('--duration', type=float, default=None, metavar='S',
                        help="simulated seconds (default: the config's run.duration_s)")
    parser.add_argument('--gains', default=None,
                        help="gain profile: paper or deployment (default: the config's "
                             'run.gains, with bringup.py --clock wall run.wall_clock_gains)')
    parser.add_argument('--network', default=None,
                        help='RBF network profile: paper or learning (keys of controller.nn '
                             "in config/rehab.yaml; default: the config's run.network, with "
                             'bringup.py --clock wall run.wall_clock_network)')
    parser.add_argument('--seed', type=int, default=None, metavar='N',
                        help="seed of the noise streams (default: the config's plant.seed)")
    parser.add_argument('--force-noise-std', type=float, default=None, metavar='X',
                        help='std of the user-force noise d(t) [N]; 0 disables it (default: '
                             "the config's plant.user_force.noise_std_n)")
    parser.add_argument('--position-noise-std', type=float, default=None, metavar='X',
                        help='std of the position-measurement noise [rad] (default: the '
                             "config's plant.position_noise_std_rad)")
    parser.add_argument('--latency-ms', type=float, default=None, metavar='X',
                        help='sensor-to-torque delay: tau(t_k) acts from t_k + X ms '
                             "(default: the config's run.latency_ms)")
    parser.add_argument('--settle', type=float, default=None, metavar='S',
                        help="error metrics over t >= S (default: the config's run.settle_s, "
                             'or a quarter of a shorter run)')
    parser.add_argument('--effects', default=None, metavar='SET',
                        help='with --plant mujoco: the non-ideal effects, ideal or realistic '
                             "(keys of plant.mujoco.effect_sets; default: the config's)")
    add_config_argument(parser)
    parser.add_argument('--summary-json', type=Path, metavar='PATH')


def add_config_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--config', type=Path, action='append', default=[], metavar='FILE',
                        help='ROS 2 parameter file layered over config/ (repeatable, later '
                             'files win; a flag you type wins over every file)')


@functools.lru_cache(maxsize=1)
def _default_settle_s() -> float:
    return float(load_tree(DEFAULT_CONFIG_FILES)[SHARED]['run']['settle_s'])


def default_settle_s(duration_s: float) -> float:
    """settle_s when nobody chose one: config/'s run.settle_s, or a quarter of a short run."""
    return min(_default_settle_s(), duration_s / 4.0)


def settle_note(args: argparse.Namespace, cfg: StackConfig) -> str | None:
    """For the summary: why settle_s is not config/'s (None when it is, or was chosen)."""
    if 'settle_s' in chosen_run(args) or cfg.run.settle_s >= _default_settle_s():
        return None
    return (f'settle_s = duration/4 = {cfg.run.settle_s:g} s for a run shorter than '
            f'{4 * _default_settle_s():g} s (--settle S to choose)')


def add_settle_note(summary: dict, args: argparse.Namespace, cfg: StackConfig) -> None:
    note = settle_note(args, cfg)
    if note is not None:
        summary['settle_note'] = note


# flag -> (node of the parameter tree, dotted key, type)
FLAG_KEYS = {
    'mode': (SHARED, 'run.mode', str),
    'scenario': (SHARED, 'run.scenario', str),
    'duration': (SHARED, 'run.duration_s', float),
    'gains': (SHARED, 'run.gains', str),
    'network': (SHARED, 'run.network', str),
    'latency_ms': (SHARED, 'run.latency_ms', float),
    'settle': (SHARED, 'run.settle_s', float),
    'seed': ('plant', 'seed', int),
    'force_noise_std': ('plant', 'user_force.noise_std_n', float),
    'position_noise_std': ('plant', 'position_noise_std_rad', float),
    'effects': ('plant', 'mujoco.effects', str),
}


def run_overrides(args: argparse.Namespace) -> dict:
    """The parameter-tree overrides of the flags the user typed (None: not typed)."""
    tree: dict = {}
    for flag, (node, key, kind) in FLAG_KEYS.items():
        value = getattr(args, flag, None)
        if value is not None:
            set_in_tree(tree, node, key, kind(value))
    return tree


def chosen_run(args: argparse.Namespace) -> dict:
    """The run.* keys the user chose: in a --config file or with a flag."""
    return merge_trees(load_tree(args.config), run_overrides(args)).get(SHARED, {}).get(
        'run', {})


def config_tree(args: argparse.Namespace, *, wall_clock: bool = False,
                script_defaults: dict | None = None, settle_fraction: float = 0.25) -> dict:
    """config/'s files, a script's own defaults (``script_defaults``, a parameter tree),
    each --config file in order, then the flags the user typed (run_overrides).

    Two values follow others unless the user chose them (a flag or a --config file):
    run.settle_s is at most ``settle_fraction`` of run.duration_s, and with
    ``wall_clock`` run.gains / run.network are run.wall_clock_gains /
    run.wall_clock_network (the paper's output-feedback gains are unstable under any
    real latency).
    """
    tree = load_tree(DEFAULT_CONFIG_FILES)
    if script_defaults:
        tree = merge_trees(tree, script_defaults)
    chosen = chosen_run(args)
    tree = merge_trees(merge_trees(tree, load_tree(args.config)), run_overrides(args))
    run = tree.setdefault(SHARED, {}).setdefault('run', {})
    if wall_clock:
        for key in ('gains', 'network'):
            if key not in chosen and f'wall_clock_{key}' in run:
                run[key] = run[f'wall_clock_{key}']
    if 'settle_s' not in chosen:
        try:
            run['settle_s'] = min(float(run['settle_s']),
                                  float(run['duration_s']) * settle_fraction)
        except (KeyError, TypeError, ValueError):
            pass             # a missing or malformed value: build_config names it
    return tree


def config_from_args(args: argparse.Namespace, *, wall_clock: bool = False) -> StackConfig:
    """config_tree, validated."""
    return build_config(config_tree(args, wall_clock=wall_clock))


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
