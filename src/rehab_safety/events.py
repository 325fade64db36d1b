"""The ``safety`` object of a run summary, and the exit code it implies (no rclpy).

Built from what the nodes write at the end of a run (``controller.json``,
``plant.json``: counters and their ``safety_events`` lists) so that a user sees every
stop, trip, clamp and rejected message in one place:

    safety = {
      'estops':          e-stops engaged (either side saw them),
      'safe_stops':      [{'t_s', 'side', 'kind', 'reason'}] limit and fault stops,
      'watchdog_trips':  {'controller_measurement': n, 'plant_command': n},
      'clamped_commands': commands the plant clamped to its own torque limit,
      'late_samples':    {'held': n, 'handovers': n} controller steps on samples older than
                         safety.resume.late_sample_ms (held), and runs of them handed over,
      'rejected':        {node: {topic: n}} messages dropped by the validators,
      'estop_resets_refused': {'controller': n, 'plant': n} ``false`` on /rehab/estop
                         while latched (refused: only the reset service releases),
      'second_publishers': {node: {topic: [publishers]}} every node's finding,
      'counted':         {node: {counter: n}} refused parameter changes and requests,
                         malformed e-stop messages, implausible samples (COUNTED),
      'events':          every event of every node in time order,
      'verdict':         'ok' | 'estop only' | 'safety event',
    }

Exit code (scripts/bringup.py, docs/guides/first-run.md): SAFETY_EVENT_EXIT (3) when a
stop was not commanded by an e-stop (a limit, a non-finite law output, the plant's
own limit) or a watchdog tripped, or an alarm that stopped nothing was raised (a
second publisher, an implausible sample, the recorder's ``recording_stopped`` when
the bag could not be written); an e-stop alone is a commanded stop and exits 0.
"""
from __future__ import annotations

import math
from collections.abc import Mapping

__all__ = ['SAFETY_EVENT_EXIT', 'RECORDING_STOPPED', 'safety_report', 'exit_code_for',
           'describe']

SAFETY_EVENT_EXIT = 3
_STOP_KINDS = ('safe_stop', 'plant_limit_stop', 'hardware_fault')
# events that make a run a 'safety event' although nothing stopped (a rogue, a liar)
# the recorder could not write (a full disk): the bag ends there, the arm is not in
# danger, the run goes on (rehab_recording.bag_files)
RECORDING_STOPPED = 'recording_stopped'
_ALARM_KINDS = ('second_publisher', 'implausible_sample', 'measurement_doubt',
                RECORDING_STOPPED)
# counters of every node the summary shows: attempts refused or survived
COUNTED = ('implausible_samples', 'samples_withheld', 'samples_unconfirmed', 'estop_malformed',
           'parameter_changes_refused', 'parameter_requests_malformed',
           'system_clock_steps')     # survived: the nodes measure on a clock that does not step


def _t(value) -> float | None:
    return None if value is None or (isinstance(value, float) and math.isnan(value)) \
        else float(value)


def safety_report(controller: Mapping | None, plant: Mapping | None,
                  rejected: Mapping[str, Mapping[str, int]] | None = None,
                  others: Mapping[str, Mapping] | None = None) -> dict:
    """Merge both sides' end-of-run statistics, and those of the ``others`` nodes
    (name -> stats: the observer, the reference), into the summary's ``safety``."""
    controller, plant = controller or {}, plant or {}
    nodes = {'controller': controller, 'plant': plant, **(others or {})}
    events = []
    for side, stats in nodes.items():
        for e in (stats or {}).get('safety_events') or []:
            events.append({'t_s': _t(e.get('t_s')), 'side': side, 'kind': e.get('kind'),
                           'reason': e.get('reason')})
    events.sort(key=lambda e: (math.inf if e['t_s'] is None else e['t_s'], e['side']))
    estops = max(int(controller.get('estop_count', 0) or 0),
                 sum(e['kind'] == 'estop' for e in events if e['side'] == 'plant'))
    stops = [e for e in events if e['kind'] in _STOP_KINDS]
    trips = {'controller_measurement': int(controller.get('watchdog_trips', 0) or 0),
             'plant_command': int(plant.get('command_watchdog_trips', 0) or 0)}
    rejected = {node: dict(sorted(per_topic.items()))
                for node, per_topic in sorted((rejected or {}).items()) if per_topic}
    report = {'estops': estops, 'safe_stops': stops, 'watchdog_trips': trips,
              'clamped_commands': int(plant.get('clamped_commands', 0) or 0),
              # steps on samples later than the gains' latency margin: held, and the
              # times a run of them handed the arm to the robot side (reentry.py)
              'late_samples': {'held': int(controller.get('late_steps_held', 0) or 0),
                               'handovers': int(controller.get('late_handovers', 0) or 0)},
              'rejected': rejected,
              'estop_resets_refused': {
                  side: int((stats.get('counters') or {}).get('estop_topic_resets_refused', 0))
                  for side, stats in (('controller', controller), ('plant', plant))},
              'second_publishers': {node: dict(stats['second_publishers'])
                                    for node, stats in nodes.items()
                                    if (stats or {}).get('second_publishers')},
              'counted': {node: counted for node, stats in nodes.items()
                          if (counted := {k: int(v) for k, v in
                                          ((stats or {}).get('counters') or {}).items()
                                          if k in COUNTED and v})},
              'events': events}
    if stops or any(trips.values()) or any(e['kind'] in _ALARM_KINDS for e in events):
        report['verdict'] = 'safety event'
    elif estops:
        report['verdict'] = 'estop only'
    else:
        report['verdict'] = 'ok'
    return report


def exit_code_for(report: Mapping) -> int:
    """SAFETY_EVENT_EXIT for a stop or trip not commanded by an e-stop, else 0."""
    return SAFETY_EVENT_EXIT if report.get('verdict') == 'safety event' else 0


def describe(report: Mapping, limit: int = 8) -> list[str]:
    """Lines for the summary table: one per event (at most ``limit``), then counts."""
    lines = []
    for e in report.get('events', [])[:limit]:
        t = 'at ?' if e['t_s'] is None else f"at {e['t_s']:.3f} s"
        lines.append(f"{e['side']}: {e['kind']} {t}: {e['reason']}")
    more = len(report.get('events', [])) - limit
    if more > 0:
        lines.append(f'... and {more} more events (summary JSON: safety.events)')
    return lines
