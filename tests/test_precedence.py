"""What a user sets is what runs: config/, then the --config files in order, then only
the flags the user typed (rehab_bringup.cli.config_tree).

Every script that runs the controller reads the same layers; each is checked here with
a file that changes every leaf of ``run`` and ``plant`` at once, and one short real run
checks that the run itself, not only its config object, used the file.
"""
from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from rehab_config.schema import DEFAULT_CONFIG_FILES, SHARED, build_config, flatten, load_tree

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / 'scripts'

# a changed string value per key: another valid choice
OTHER_CHOICE = {'run.mode': 'state_feedback', 'run.scenario': 'step',
                'run.gains': 'deployment', 'run.network': 'learning',
                'run.wall_clock_gains': 'paper', 'run.wall_clock_network': 'paper',
                'plant.mujoco.effects': 'realistic',
                'plant.canopen.interface': 'socketcan', 'plant.canopen.channel': 'can1',
                'plant.canopen.eds_file': 'drives.eds'}


def changed(key: str, value):
    """A valid value other than ``value`` for the leaf ``key``."""
    if key in OTHER_CHOICE:
        return OTHER_CHOICE[key]
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return value + 1
    if isinstance(value, float):
        return round(value + 0.5, 6)
    if isinstance(value, list):
        return [changed(key, v) for v in value]
    raise AssertionError(f'{key}: no rule to change {value!r}; add one to changed()')


def user_leaves() -> dict[str, object]:
    """Every leaf of run (/**) and plant in config/, changed: 'run.x' / 'plant.x.y'."""
    tree = load_tree(DEFAULT_CONFIG_FILES)
    leaves = {f'run.{k}': v for k, v in flatten(tree[SHARED]['run']).items()}
    leaves |= {f'plant.{k}': v for k, v in flatten(tree['plant']).items()}
    return {key: changed(key, value) for key, value in leaves.items()}


def parameter_file(path: Path, leaves: dict) -> Path:
    shared: dict = {}
    plant: dict = {}
    for key, value in leaves.items():
        section, *parts = key.split('.')
        node = shared.setdefault('run', {}) if section == 'run' else plant
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    body = {}
    if shared:
        body[SHARED] = {'ros__parameters': shared}
    if plant:
        body['plant'] = {'ros__parameters': plant}
    path.write_text(yaml.safe_dump(body))
    return path


def value_at(cfg, key: str):
    """The value of ``key`` ('run.x', 'plant.x.y') in a StackConfig, as plain lists."""
    obj = cfg
    for part in key.split('.'):
        obj = obj[part] if isinstance(obj, dict) else getattr(obj, part)
    if isinstance(obj, (np.ndarray, tuple)):
        return [v.item() if hasattr(v, 'item') else v for v in obj]
    return obj


def differences(cfg, expected: dict) -> dict:
    return {key: (value_at(cfg, key), want) for key, want in expected.items()
            if value_at(cfg, key) != want}


def load_script(name: str):
    """Import scripts/NAME.py as a module (its main() is not run)."""
    if str(SCRIPTS) not in sys.path:
        sys.path.insert(0, str(SCRIPTS))
    spec = importlib.util.spec_from_file_location(f'precedence_{name}', SCRIPTS / f'{name}.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# each script's own way from its command line to the config of its runs
def simulate_config(argv, tmp_path):
    from rehab_bringup.cli import config_from_args
    return config_from_args(load_script('simulate').parse_args(argv))


def bringup_config(argv, tmp_path):
    """The config bringup validates, rebuilt from the parameter file the nodes read."""
    from rehab_bringup import bringup
    _, params = bringup.build_params(bringup.parse_args(argv), tmp_path)
    return build_config(load_tree([params]))


def reproduce_config(argv, tmp_path):
    script = load_script('reproduce_paper')
    return build_config(script.resolve(script.parse_args(argv)))


def latency_sweep_config(argv, tmp_path):
    script = load_script('latency_sweep')
    return build_config(script.base_tree(script.parse_args(argv)))


def mujoco_results_config(argv, tmp_path):
    script = load_script('mujoco_results')
    return build_config(script.base_tree(script.build_parser().parse_args(argv)))


def sweep_config(argv, tmp_path):
    from rehab_sweep.spec import load_sweep
    script = load_script('sweep')
    spec = tmp_path / 'spec.yaml'
    spec.write_text('axes:\n  run.stability_error_bound_rad: [0.25]\n')
    args = script.parse_args([str(spec), '--out', str(tmp_path / 'out'), *argv])
    return load_sweep(args.spec, config_files=args.config).configs[0]


RESOLVERS = {'simulate': simulate_config, 'bringup': bringup_config,
             'reproduce_paper': reproduce_config, 'latency_sweep': latency_sweep_config,
             'mujoco_results': mujoco_results_config, 'sweep': sweep_config}
# what a script sets itself, whatever the file says: the axes it runs over
OWN_AXES = {'sweep': {'run.stability_error_bound_rad'}}


@pytest.mark.parametrize('script', sorted(RESOLVERS))
def test_every_run_and_plant_key_of_a_config_file_reaches_the_run(script, tmp_path):
    leaves = user_leaves()
    assert {'run.duration_s', 'run.gains', 'plant.seed', 'plant.user_force.noise_std_n',
            'plant.mujoco.effects'} <= set(leaves)
    user = parameter_file(tmp_path / 'user.yaml', leaves)
    expected = {k: v for k, v in leaves.items() if k not in OWN_AXES.get(script, ())}
    cfg = RESOLVERS[script](['--config', str(user)], tmp_path)
    assert differences(cfg, expected) == {}


@pytest.mark.parametrize('script', ['simulate', 'bringup', 'reproduce_paper'])
def test_later_files_win_and_a_typed_flag_wins_over_every_file(script, tmp_path):
    first = parameter_file(tmp_path / 'a.yaml', {'run.duration_s': 12.0, 'plant.seed': 4,
                                                   'run.settle_s': 2.0})
    second = parameter_file(tmp_path / 'b.yaml', {'run.duration_s': 14.0})
    cfg = RESOLVERS[script](['--config', str(first), '--config', str(second)], tmp_path)
    assert (cfg.run.duration_s, cfg.plant.seed, cfg.run.settle_s) == (14.0, 4, 2.0)
    cfg = RESOLVERS[script](['--config', str(first), '--duration', '9', '--seed', '7'],
                            tmp_path)
    assert (cfg.run.duration_s, cfg.plant.seed, cfg.run.settle_s) == (9.0, 7, 2.0)


def test_an_unchosen_settle_time_is_a_quarter_of_a_short_run_from_a_file(tmp_path):
    short = parameter_file(tmp_path / 'short.yaml', {'run.duration_s': 8.0})
    assert simulate_config(['--config', str(short)], tmp_path).run.settle_s == 2.0
    assert simulate_config(['--config', str(short), '--settle', '3'],
                           tmp_path).run.settle_s == 3.0
    assert simulate_config([], tmp_path).run.settle_s == 5.0


def test_wall_clock_profiles_apply_only_where_the_user_chose_none(tmp_path):
    defaults = load_tree(DEFAULT_CONFIG_FILES)[SHARED]['run']
    cfg = bringup_config(['--clock', 'wall'], tmp_path)
    assert (cfg.run.gains, cfg.run.network) == (defaults['wall_clock_gains'],
                                                defaults['wall_clock_network'])
    mine = parameter_file(tmp_path / 'mine.yaml', {'run.gains': 'paper'})
    cfg = bringup_config(['--clock', 'wall', '--config', str(mine)], tmp_path)
    assert (cfg.run.gains, cfg.run.network) == ('paper', defaults['wall_clock_network'])
    cfg = bringup_config(['--clock', 'wall', '--network', 'paper'], tmp_path)
    assert (cfg.run.gains, cfg.run.network) == (defaults['wall_clock_gains'], 'paper')


def test_a_controller_key_in_a_file_reaches_the_paper_scripts(tmp_path):
    """The docs' example (docs/guides/reproduce-paper.md): a gain changed in a file."""
    user = tmp_path / 'gain.yaml'
    user.write_text(yaml.safe_dump({'controller': {'ros__parameters': {
        'gains': {'paper': {'output_feedback': {'k1': [150.0, 60.0]}}}}}}))
    for script in ('reproduce_paper', 'latency_sweep', 'simulate', 'bringup'):
        cfg = RESOLVERS[script](['--config', str(user)], tmp_path)
        assert value_at(cfg.controller.gain_set('paper', 'output_feedback'), 'k1') == [
            150.0, 60.0], script


def run_script(args: list, timeout: float = 300) -> subprocess.CompletedProcess:
    out = subprocess.run([sys.executable, *map(str, args)], cwd=ROOT, capture_output=True,
                         text=True, timeout=timeout)
    assert out.returncode == 0, out.stderr[-3000:]
    return out


FILE_RUN = {'run.mode': 'state_feedback', 'run.scenario': 'step', 'run.gains': 'deployment',
            'run.network': 'learning', 'run.duration_s': 1.5, 'run.settle_s': 0.4}


def test_a_simulated_run_uses_the_file_and_only_the_flags_typed(tmp_path):
    user = parameter_file(tmp_path / 'user.yaml', FILE_RUN)
    out = tmp_path / 'summary.json'
    run_script([SCRIPTS / 'simulate.py', '--quiet', '--config', user, '--summary-json', out])
    summary = json.loads(out.read_text())
    assert {k: summary[k] for k in ('mode', 'scenario', 'gains', 'network', 'duration_s',
                                    'settle_s')} == {
        'mode': 'state_feedback', 'scenario': 'step', 'gains': 'deployment',
        'network': 'learning', 'duration_s': 1.5, 'settle_s': 0.4}
    assert summary['ticks'] == 1500


def test_the_paper_study_runs_the_files_gains_and_duration(tmp_path):
    user = parameter_file(tmp_path / 'user.yaml', FILE_RUN)
    run_script([SCRIPTS / 'reproduce_paper.py', '--config', user, '--modes', 'model_based',
                '--scenarios', 'circle', '--baselines', '', '--out', tmp_path / 'paper'])
    (result,) = json.loads((tmp_path / 'paper' / 'results.json').read_text())
    summary = result['summary']
    # the study's own axes (law, scenario) are the script's; the rest is the file's
    assert (summary['mode'], summary['scenario']) == ('model_based', 'circle')
    assert (summary['gains'], summary['network'], summary['duration_s'],
            summary['settle_s']) == ('deployment', 'learning', 1.5, 0.4)
