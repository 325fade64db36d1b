"""Tier 1: parameter files load, and every bad value is a ConfigError naming its key."""
from __future__ import annotations

import re

import numpy as np
import pytest
from numpy.testing import assert_allclose

from rehab_config.errors import ConfigError
from rehab_config.schema import (
    DEFAULT_CONFIG_FILES,
    build_config,
    flatten,
    load_config,
    load_tree,
    merge_trees,
    node_view,
    runtime_params,
    unflatten,
)
from rehab_msgs_py.errors import NonFiniteError, RehabError, ShapeError
from rehab_msgs_py.validation import as_finite_vector, as_vector, check_finite


# --------------------------------------------------------------------- defaults
def test_default_config_loads_with_table1_and_paper_values():
    cfg = load_config()
    assert_allclose(cfg.robot.link_mass_kg, [2.0, 0.85])
    assert_allclose(cfg.robot.link_length_m, [0.35, 0.31])
    assert cfg.robot.gravity_mps2 == 9.81
    assert cfg.dt_s == pytest.approx(1e-3)
    assert cfg.ticks == 40000                              # 40 s at 1 kHz
    assert (cfg.run.mode, cfg.run.scenario, cfg.run.gains) == (
        'output_feedback', 'circle', 'paper')
    assert set(cfg.scenarios) == {'circle', 'mass_change', 'step'}
    assert cfg.observer.epsilon == 1e-3
    assert_allclose(cfg.observer.lambda1, [4.0, 2.0])
    assert_allclose(cfg.controller.robust.force_bound_n, [3.0, 3.4])
    assert_allclose(cfg.gain_set.k1, [200.0, 80.0])         # paper, output feedback
    assert_allclose(cfg.gain_set.k2, [60.0, 20.0])
    assert cfg.scenarios['mass_change'].has_mass_change
    assert not cfg.scenarios['circle'].has_mass_change


def test_overrides_merge_over_the_files():
    cfg = load_config(overrides={'/**': {'run': {'mode': 'state_feedback'}},
                                 'observer': {'discretization': 'foh'}})
    assert cfg.run.mode == 'state_feedback'
    assert cfg.observer.discretization == 'foh'
    assert_allclose(cfg.gain_set.k1, [50.0, 50.0])
    assert cfg.run.scenario == 'circle'                     # untouched keys kept


def test_config_arrays_are_read_only():
    cfg = load_config()
    with pytest.raises(ValueError):
        cfg.robot.link_mass_kg[0] = 5.0


# ------------------------------------------------------------------ bad values
@pytest.mark.parametrize('overrides, key', [
    ({'/**': {'robot': {'link_mass_kg': [-2.0, 0.85]}}}, 'robot.link_mass_kg'),
    ({'/**': {'robot': {'link_length_m': [0.35]}}}, 'robot.link_length_m'),
    ({'/**': {'robot': {'gravity_mps2': 'strong'}}}, 'robot.gravity_mps2'),
    ({'/**': {'loop': {'rate_hz': 0.0}}}, 'loop.rate_hz'),
    ({'/**': {'run': {'mode': 'lqr'}}}, 'run.mode'),
    ({'/**': {'run': {'scenario': 'figure_eight'}}}, 'run.scenario'),
    ({'/**': {'run': {'gains': 'aggressive'}}}, 'run.gains'),
    ({'/**': {'run': {'settle_s': 50.0}}}, 'run.settle_s'),
    ({'/**': {'scenarios': {'step': {'reference': 'square'}}}}, 'scenarios.step.reference'),
    ({'controller': {'gains': {'paper': {'output_feedback': {'k1': [200.0]}}}}},
     'controller.gains.paper.output_feedback.k1'),
    ({'controller': {'gains': {'deployment': {'model_based': {'k2': [8.0, 0.0]}}}}},
     'controller.gains.deployment.model_based.k2'),
    ({'/**': {'safety': {'torque_limit_nm': [50.0, float('nan')]}}}, 'safety.torque_limit_nm'),
    ({'controller': {'robust': {'term': 'huge'}}}, 'controller.robust.term'),
    ({'controller': {'model_based_knows_mass_change': 1}},
     'controller.model_based_knows_mass_change'),
    ({'observer': {'discretization': 'tustin'}}, 'observer.discretization'),
    ({'observer': {'epsilon': -1e-3}}, 'observer.epsilon'),
    ({'plant': {'seed': 1.5}}, 'plant.seed'),
    ({'plant': {'integrator_substeps': 0}}, 'plant.integrator_substeps'),
    ({'plant': {'user_force': {'noise_std_n': -1.0}}}, 'plant.user_force.noise_std_n'),
    ({'/**': {'safety': {'stop': {'category': 2}}}}, 'safety.stop.category'),
    ({'/**': {'safety': {'stop': {'category': 3}}}}, 'safety.stop.category'),
    ({'/**': {'safety': {'stop': {'category': True}}}}, 'safety.stop.category'),
])
def test_bad_value_raises_config_error_naming_the_key(overrides, key):
    with pytest.raises(ConfigError, match=rf'^{re.escape(key)}: expected'):
        load_config(overrides=overrides)


def test_negative_mass_message_says_what_was_expected_and_got():
    with pytest.raises(ConfigError) as info:
        load_config(overrides={'/**': {'robot': {'link_mass_kg': [-2.0, 0.85]}}})
    assert str(info.value) == 'robot.link_mass_kg: expected positive numbers, got [-2.0, 0.85]'


def test_wrong_length_gain_message():
    with pytest.raises(ConfigError, match=re.escape(
            'controller.gains.paper.output_feedback.k1: expected a list of 2 numbers, '
            'got [200.0]')):
        load_config(overrides={'controller': {'gains': {'paper': {
            'output_feedback': {'k1': [200.0]}}}}})


@pytest.mark.parametrize('overrides, key', [
    ({'observer': {'bogus': 1}}, 'observer.bogus'),
    ({'/**': {'robot': {'link_mas_kg': [2.0, 0.85]}}}, 'robot.link_mas_kg'),
    ({'/**': {'extra_section': {}}}, 'extra_section'),
    ({'controller': {'nn': {'paper': {'centres': 256}}}}, 'controller.nn.paper.centres'),
    ({'plant': {'user_force': {'phase': 0.0}}}, 'plant.user_force.phase'),
])
def test_unknown_key_raises_config_error_naming_it(overrides, key):
    with pytest.raises(ConfigError, match=rf'^{re.escape(key)}: unknown key'):
        load_config(overrides=overrides)


def test_node_sections_without_parameters_reject_keys():
    with pytest.raises(ConfigError, match=r'^recorder.bag_dir: unknown key'):
        load_config(overrides={'recorder': {'bag_dir': '/tmp/x'}})


# ------------------------------------------------------------- runtime options
def test_runtime_defaults():
    rt = runtime_params({})
    assert (rt.clock, rt.log_dir, rt.drain_on_signal) == ('sim', '', True)
    assert rt.batch_period_s == 0.01 and rt.drain_max_s == 5.0


def test_runtime_values_are_typed():
    rt = runtime_params({'clock': 'wall', 'lag_warn_s': 1, 'autostart': False})
    assert (rt.clock, rt.lag_warn_s, rt.autostart) == ('wall', 1.0, False)
    assert isinstance(rt.lag_warn_s, float)


@pytest.mark.parametrize('options, message', [
    ({'clock': 'steady'}, "runtime.clock: expected one of ['sim', 'wall'], got 'steady'"),
    ({'drain_on_signal': 'yes'}, "runtime.drain_on_signal: expected true or false, got 'yes'"),
    ({'drain_max_s': -1.0}, 'runtime.drain_max_s: expected a positive number, got -1.0'),
    ({'batch_period_s': 0}, 'runtime.batch_period_s: expected a positive number, got 0'),
    ({'log_dir': 5}, 'runtime.log_dir: expected a string, got 5'),
    ({'bag_dri': '/tmp/x'}, 'runtime.bag_dri: unknown key (did you mean `bag_dir`?)'),
])
def test_bad_runtime_option_raises_config_error_naming_it(options, message):
    with pytest.raises(ConfigError, match=f'^{re.escape(message)}$'):
        runtime_params(options)


def test_unknown_node_name_raises():
    with pytest.raises(ConfigError, match=r'^planner: unknown node name'):
        load_config(overrides={'planner': {'rate': 1}})


def test_missing_key_raises():
    tree = load_tree(DEFAULT_CONFIG_FILES)
    del tree['observer']['epsilon']
    with pytest.raises(ConfigError, match=r'^observer.epsilon: missing$'):
        build_config(tree)


# ----------------------------------------------------------------------- files
def test_missing_file_raises_config_error(tmp_path):
    missing = tmp_path / 'nope.yaml'
    with pytest.raises(ConfigError, match=r'could not read parameter file .*nope\.yaml'):
        load_config([missing])


def test_invalid_yaml_raises_config_error(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('a: [1, 2\n')
    with pytest.raises(ConfigError, match='not valid YAML'):
        load_tree([bad])


def test_file_without_ros_parameters_raises(tmp_path):
    bad = tmp_path / 'flat.yaml'
    bad.write_text('observer:\n  epsilon: 0.001\n')
    with pytest.raises(ConfigError, match='observer: expected exactly one key `ros__parameters`'):
        load_tree([bad])


def test_later_files_win(tmp_path):
    extra = tmp_path / 'extra.yaml'
    extra.write_text('observer:\n  ros__parameters:\n    discretization: foh\n')
    cfg = load_config([*DEFAULT_CONFIG_FILES, extra])
    assert cfg.observer.discretization == 'foh'
    assert cfg.observer.epsilon == 1e-3


# ------------------------------------------------------------- tree utilities
def test_unflatten_hand_example():
    flat = {'a.b': 1, 'a.c.d': (2.0, 3.0), 'e': 'x'}
    assert unflatten(flat) == {'a': {'b': 1, 'c': {'d': [2.0, 3.0]}}, 'e': 'x'}


def test_flatten_unflatten_round_trip_on_the_real_tree():
    tree = load_tree(DEFAULT_CONFIG_FILES)
    for node in tree:
        flat = flatten(tree[node])
        assert all(not isinstance(v, dict) for v in flat.values())
        assert unflatten(flat) == tree[node]
    assert flatten({'robot': {'link_mass_kg': [2.0, 0.85]}}) == {
        'robot.link_mass_kg': [2.0, 0.85]}


def test_rebuilt_from_flat_parameters_equals_the_file_config():
    tree = load_tree(DEFAULT_CONFIG_FILES)
    rebuilt = {node: unflatten(flatten(body)) for node, body in tree.items()}
    assert build_config(rebuilt).run == build_config(tree).run


def test_merge_trees_is_deep_and_does_not_mutate():
    base = {'a': {'b': 1, 'c': 2}}
    merged = merge_trees(base, {'a': {'c': 3}})
    assert merged == {'a': {'b': 1, 'c': 3}}
    assert base == {'a': {'b': 1, 'c': 2}}


def test_node_view_merges_shared_and_own_parameters():
    tree = {'/**': {'x': 1, 'y': 2}, 'plant': {'y': 3}}
    assert node_view(tree, 'plant') == {'x': 1, 'y': 3}
    assert node_view(tree, 'observer') == {'x': 1, 'y': 2}


# ----------------------------------------------------------------- validation
def test_as_finite_vector_returns_float64():
    v = as_finite_vector([1, 2], 2, 'x')
    assert v.dtype == np.float64 and v.shape == (2,)


def test_wrong_length_is_a_shape_error_naming_the_field():
    with pytest.raises(ShapeError, match=re.escape(
            'joint_states.position: expected 2 values, got shape (3,)')):
        as_finite_vector([0.0, 1.0, 2.0], 2, 'joint_states.position')


def test_two_dimensional_input_is_a_shape_error():
    with pytest.raises(ShapeError, match=re.escape('cmd: expected 2 values, got shape (1, 2)')):
        as_vector([[1.0, 2.0]], 2, 'cmd')


def test_non_numeric_input_is_a_shape_error():
    with pytest.raises(ShapeError, match=r"^cmd: expected 2 numbers, got \['a', 'b'\]"):
        as_vector(['a', 'b'], 2, 'cmd')


@pytest.mark.parametrize('bad', [np.nan, np.inf, -np.inf])
def test_non_finite_is_a_non_finite_error_showing_the_values(bad):
    with pytest.raises(NonFiniteError, match=r'^effort: expected finite values, got \[1\.0, '):
        as_finite_vector([1.0, bad], 2, 'effort')


def test_validation_errors_are_rehab_and_value_errors():
    for cls in (ShapeError, NonFiniteError, ConfigError):
        assert issubclass(cls, RehabError) and issubclass(cls, ValueError)
    arr = np.array([1.0, 2.0])
    assert check_finite(arr, 'a') is arr


def test_network_profile_is_chosen_by_run_network():
    paper = load_config()
    assert paper.run.network == 'paper'
    assert paper.controller.nn is paper.controller.networks['paper']
    assert paper.controller.nn.centers == 'corners'
    assert paper.controller.nn.weight_bound == float('inf')
    learning = load_config(overrides={'/**': {'run': {'network': 'learning'}}})
    nn = learning.controller.nn
    assert nn.centers == 'grid' and nn.grid_levels == (7, 7, 1, 1, 1, 1, 1, 1)
    assert nn.structure != paper.controller.nn.structure


def test_unknown_network_profile_is_named():
    with pytest.raises(ConfigError, match=re.escape(
            "run.network: expected one of ['learning', 'paper'], got 'big'")):
        load_config(overrides={'/**': {'run': {'network': 'big'}}})


@pytest.mark.parametrize('key, known', [('wall_clock_network', "['learning', 'paper']"),
                                        ('wall_clock_gains', "['deployment', 'paper']")])
def test_unknown_wall_clock_profile_is_named(key, known):
    with pytest.raises(ConfigError, match=re.escape(
            f"run.{key}: expected one of {known}, got 'big'")):
        load_config(overrides={'/**': {'run': {key: 'big'}}})


def test_wall_clock_bringup_gets_the_configured_profile(tmp_path):
    from rehab_bringup.bringup import build_params, parse_args

    def run_of(*argv):
        return build_params(parse_args(list(argv)), tmp_path)[0].run
    wall = run_of('--clock', 'wall')
    cfg = load_config()
    assert (wall.gains, wall.network) == (cfg.run.wall_clock_gains, cfg.run.wall_clock_network)
    assert (wall.gains, wall.network) == ('deployment', 'learning')
    lockstep = run_of()
    assert (lockstep.gains, lockstep.network) == (cfg.run.gains, cfg.run.network)
    other = tmp_path / 'other.yaml'
    other.write_text("/**:\n  ros__parameters:\n    run:\n      wall_clock_network: paper\n")
    assert run_of('--clock', 'wall', '--config', str(other)).network == 'paper'
    assert run_of('--clock', 'wall', '--network', 'paper', '--gains', 'paper').gains == 'paper'


def test_grid_levels_must_be_eight_positive_integers():
    with pytest.raises(ConfigError, match=r'^controller.nn.learning.grid_levels: expected a '
                                          r'list of 8 integers >= 1'):
        load_config(overrides={'controller': {'nn': {'learning': {'grid_levels': [7, 7]}}}})


def test_bringup_checks_runtime_options_before_starting_a_node(tmp_path):
    from rehab_bringup.supervisor import NodeProcess, NodeSpec
    spec = NodeSpec('plant', 'rehab_robot.node', [], {'runtime.clock': 'walll'})
    with pytest.raises(ConfigError, match=r"^runtime.clock: expected one of \['sim', 'wall'\]"):
        NodeProcess(spec, {}, tmp_path)
    assert not (tmp_path / 'plant.log').exists()            # nothing was started


def test_stop_category_2_is_refused_by_name_not_run_as_1():
    with pytest.raises(ConfigError) as info:
        load_config(overrides={'/**': {'safety': {'stop': {'category': 2}}}})
    assert str(info.value) == (
        'safety.stop.category: expected 0 (cut the torque) or 1 (controlled stop; '
        'category 2, holding with power, is 1 with after_stop: hold), got 2')
    for category in (0, 1):
        cfg = load_config(overrides={'/**': {'safety': {'stop': {'category': category}}}})
        assert cfg.safety.stop.category == category
