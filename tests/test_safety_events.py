"""Tier 1: the summary's ``safety`` object and the exit code it implies (no ROS)."""
from __future__ import annotations

from rehab_safety.events import SAFETY_EVENT_EXIT, describe, exit_code_for, safety_report

CONTROLLER = {'estop_count': 1, 'watchdog_trips': 0, 'safety_events': [
    {'t_s': 7.0, 'kind': 'estop', 'reason': 'emergency stop'}]}
PLANT = {'command_watchdog_trips': 0, 'clamped_commands': 2, 'safety_events': [
    {'t_s': 7.001, 'kind': 'estop', 'reason': 'emergency stop'}]}


def test_an_estop_alone_is_reported_and_exits_0():
    report = safety_report(CONTROLLER, PLANT, {'plant': {'/effort_controller/commands': 3},
                                                'observer': {}})
    assert report['estops'] == 1
    assert report['safe_stops'] == []
    assert report['clamped_commands'] == 2
    assert report['rejected'] == {'plant': {'/effort_controller/commands': 3}}
    assert [e['side'] for e in report['events']] == ['controller', 'plant']
    assert report['verdict'] == 'estop only'
    assert exit_code_for(report) == 0


def test_a_limit_stop_or_a_watchdog_trip_is_a_safety_event_with_exit_3():
    limit = {'safety_events': [{'t_s': 2.5, 'kind': 'safe_stop',
                                'reason': 'joint2 velocity 21.000 rad/s beyond +-20.0 rad/s'}]}
    report = safety_report(limit, {})
    assert report['safe_stops'][0] == {'t_s': 2.5, 'side': 'controller', 'kind': 'safe_stop',
                                       'reason': 'joint2 velocity 21.000 rad/s beyond '
                                                 '+-20.0 rad/s'}
    assert exit_code_for(report) == SAFETY_EVENT_EXIT == 3
    trip = safety_report({}, {'command_watchdog_trips': 1, 'safety_events': [
        {'t_s': None, 'kind': 'command_watchdog', 'reason': 'no fresh command for 21 ticks'}]})
    assert trip['watchdog_trips'] == {'controller_measurement': 0, 'plant_command': 1}
    assert exit_code_for(trip) == 3
    assert describe(trip) == ['plant: command_watchdog at ?: no fresh command for 21 ticks']


def test_a_quiet_run_is_ok():
    report = safety_report({'estop_count': 0}, {'command_watchdog_trips': 0})
    assert (report['verdict'], exit_code_for(report), report['events']) == ('ok', 0, [])


def test_refused_topic_resets_of_each_side_are_in_the_report_and_change_no_verdict():
    report = safety_report({**CONTROLLER, 'counters': {'estop_topic_resets_refused': 250}},
                           {**PLANT, 'counters': {'estop_topic_resets_refused': 248}})
    assert report['estop_resets_refused'] == {'controller': 250, 'plant': 248}
    assert report['verdict'] == 'estop only'
    assert safety_report({}, {})['estop_resets_refused'] == {'controller': 0, 'plant': 0}


def test_every_nodes_events_second_publishers_and_refusals_are_in_the_report():
    """The observer (no safety side) names a second publisher and implausible
    samples; the counters of attempts refused or survived are listed per node."""
    observer = {'second_publishers': {'/joint_states': ['/plant', '/rogue']},
                'counters': {'implausible_samples': 7, 'samples_withheld': 12,
                             'missed_samples': 3},
                'safety_events': [{'t_s': 4.2, 'kind': 'implausible_sample', 'reason': 'j'},
                                  {'t_s': 4.1, 'kind': 'second_publisher', 'reason': 'r'}]}
    plant = {'counters': {'estop_malformed': 2, 'parameter_changes_refused': 1}}
    report = safety_report({}, plant, None, {'observer': observer, 'reference': {}})
    assert report['second_publishers'] == {'observer': {'/joint_states': ['/plant', '/rogue']}}
    assert report['counted'] == {
        'observer': {'implausible_samples': 7, 'samples_withheld': 12},
        'plant': {'estop_malformed': 2, 'parameter_changes_refused': 1}}
    assert [(e['side'], e['kind']) for e in report['events']] == [
        ('observer', 'second_publisher'), ('observer', 'implausible_sample')]
    assert report['verdict'] == 'safety event' and exit_code_for(report) == 3


def test_refused_parameters_alone_change_no_verdict():
    report = safety_report({'counters': {'parameter_changes_refused': 3}}, {})
    assert report['counted'] == {'controller': {'parameter_changes_refused': 3}}
    assert report['verdict'] == 'ok'
