#!/usr/bin/env python3
"""Start the rehab node graph (plant, reference, observer, controller) as processes.

    .venv/bin/python scripts/bringup.py --mode output_feedback            # sim lockstep
    .venv/bin/python scripts/bringup.py --mode output_feedback --clock wall --duration 60

The ROS 2 `launch` tool is not available from PyPI, so this script does its job:
validate the parameters, start each node with `--ros-args --params-file`, keep
discovery on localhost in its own domain, show progress, stop everything cleanly
(end of run, Ctrl-C, SIGTERM or a dead node) and print the same summary as
scripts/simulate.py, plus timing.
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import os
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rehab_analysis.graph_log import assemble_trajectory, load_node_log, trajectory_from_controller
from rehab_analysis.summary import compute_summary, format_summary_table
from rehab_bringup.cli import (
    add_run_arguments,
    add_settle_note,
    fail,
    run_overrides,
    write_summary_json,
)
from rehab_bringup.live import BringupLive  # --live
from rehab_bringup.nodes import COMPOSED_MODULE, module_of, plant_start_parameters
from rehab_bringup.progress import RateFromFirstTick
from rehab_bringup.recording import BringupRecording  # --record
from rehab_bringup.supervisor import NodeDied, NodeSpec, Supervisor, graph_environment
from rehab_config.schema import (
    DEFAULT_CONFIG_FILES,
    NODE_NAMES,
    build_config,
    dump_tree,
    load_tree,
    merge_trees,
)
from rehab_msgs_py.contract import REFERENCE_RESEND_TICKS
from rehab_msgs_py.errors import ConfigError
from rehab_safety.events import SAFETY_EVENT_EXIT, describe, exit_code_for, safety_report

STARTUP_TIMEOUT_S = 60.0


class Interrupted(Exception):
    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(signal.Signals(signum).name)


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    add_run_arguments(parser, default_gains=None)
    parser.add_argument('--clock', choices=('sim', 'wall'), default='sim',
                        help='sim: deterministic lockstep on /clock (default); '
                             'wall: real-time 1 kHz')
    parser.add_argument('--domain-id', type=int, default=None, metavar='N',
                        help='ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID or 42)')
    parser.add_argument('--open-discovery', action='store_true',
                        help='let DDS discovery leave this host (multi-machine setups)')
    parser.add_argument('--run-dir', type=Path, metavar='DIR',
                        help='keep node logs and the merged parameter file here')
    parser.add_argument('--plant', choices=('sim', 'external'), default='sim',
                        help='sim: our simulated robot (default); external: start everything '
                             'but the plant and drive a hardware driver (README, "Driver '
                             'contract")')
    parser.add_argument('--composed', action='store_true',
                        help='run all nodes in one process on one executor (faster)')
    parser.add_argument('--control-process', action='store_true',
                        help='the plant (robot driver) in its own process, reference, observer '
                             'and controller as nodes of ONE control process (as '
                             'ros2_control\'s controller_manager hosts its controllers)')
    parser.add_argument('--chain', choices=('on', 'off'), default='on',
                        help='with --control-process in output feedback: the observer hands '
                             'its estimate to the controller in the same callback, as '
                             'ros2_control chains controllers, instead of over DDS '
                             '(runtime.chain_state; still published for a recorder)')
    parser.add_argument('--quiet', action='store_true', help='no progress line')
    parser.add_argument('--realtime', choices=('auto', 'on', 'off'),
                        default=os.environ.get('REHAB_REALTIME', 'auto'),
                        help='SCHED_FIFO priority and mlockall for the nodes on the 1 kHz '
                             'path (runtime.rt_*); auto: on with --clock wall (default: '
                             '$REHAB_REALTIME or auto; the tests set off)')
    parser.add_argument('--fast-path', choices=('on', 'off'), default='on',
                        help='hot topics as prebuilt/raw CDR (runtime.fast_path; '
                             'README "Raw fast path")')
    parser.add_argument('--cpus', default='', metavar='LIST',
                        help='CPU affinity of every node process, e.g. 1 (runtime.rt_cpus; '
                             'with or without --realtime; --rt-cpus wins for the plant). '
                             'A lockstep is one chain of hops: on one CPU no hop wakes the '
                             'other CPU (README, issue 8)')
    parser.add_argument('--rt-cpus', default='', metavar='LIST',
                        help='with --realtime: pin the plant to these CPUs, e.g. 1 '
                             '(runtime.rt_cpus; default: any CPU)')
    BringupRecording.add_argument(parser)  # --record
    BringupLive.add_argument(parser)  # --live
    args = parser.parse_args(argv)
    if args.composed and args.control_process:
        parser.error('--composed and --control-process: choose one layout')
    if args.realtime not in ('auto', 'on', 'off'):
        parser.error(f'REHAB_REALTIME: expected auto, on or off, got {args.realtime!r}')
    if args.gains is None:
        # The paper's output-feedback gains are unstable under any real latency.
        args.gains = 'deployment' if args.clock == 'wall' else 'paper'
    if args.domain_id is None:
        args.domain_id = int(os.environ.get('ROS_DOMAIN_ID', '42'))
    # Fast DDS takes 0..232 on Linux; 0..101 keeps clear of the ephemeral ports.
    if not 0 <= args.domain_id <= 232:
        parser.error(f'--domain-id: expected 0..232 (0..101 is safest), got {args.domain_id}')
    return args


def build_params(args: argparse.Namespace, run_dir: Path):
    """Validate everything before any node starts; write one merged parameter file."""
    tree = load_tree([*DEFAULT_CONFIG_FILES, *args.config])
    tree = merge_trees(tree, run_overrides(args))
    cfg = build_config(tree)
    return cfg, dump_tree(tree, run_dir / 'params.yaml')


class Progress:
    """Follows /diagnostics (1 Hz per node) to show sim time, RTF and error."""

    def __init__(self, env: dict[str, str]):
        os.environ.update({k: env[k] for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')})
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        self.rclpy = rclpy
        rclpy.init(args=['bringup_monitor'], signal_handler_options=rclpy.SignalHandlerOptions.NO)
        self.node = rclpy.create_node('bringup_monitor')
        self.values: dict[str, dict[str, str]] = {}
        self.rate: RateFromFirstTick | None = None
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)

    def _on_diag(self, msg) -> None:
        for status in msg.status:
            self.values[status.name] = {kv.key: kv.value for kv in status.values}

    def spin(self, seconds: float) -> None:
        self.rclpy.spin_once(self.node, timeout_sec=seconds)

    def line(self, dt_s: float, total_ticks: int) -> str | None:
        """The progress line; its RTF counts from the first tick seen, not from start-up."""
        plant = self.values.get('rehab/plant')
        if not plant or 'tick' not in plant:
            return None
        tick = int(plant['tick'])
        if self.rate is None:
            self.rate = RateFromFirstTick(dt_s)
        rtf = self.rate.update(tick, time.monotonic())
        rtf_txt = '  RTF   -- ' if rtf is None else f'  RTF {rtf:5.2f}x'
        ctrl = self.values.get('rehab/controller', {})
        err = ctrl.get('z1_norm')
        err_txt = f'  |z1| {float(err):.2e} rad' if err not in (None, 'None') else ''
        return (f't = {tick * dt_s:6.2f} / {total_ticks * dt_s:.1f} s '
                f'({100.0 * tick / total_ticks:5.1f} %){rtf_txt}{err_txt}')

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.shutdown()


def node_specs(args, cfg, params_file: Path, run_dir: Path) -> list[NodeSpec]:
    uses_observer = cfg.run.mode == 'output_feedback'
    names = ['reference', 'controller'] + (['observer'] if uses_observer else [])
    # No node takes rclpy's /clock subscription (use_sim_time): they pair by stamp,
    # and /clock at 1 kHz to every node would cost a delivery per node and tick.
    common = {'runtime.clock': args.clock, 'runtime.log_dir': str(run_dir),
              'use_sim_time': 'false', 'runtime.fast_path': str(args.fast_path == 'on').lower()}
    if args.cpus:
        common['runtime.rt_cpus'] = args.cpus
    # --control-process: the observer hands its output to the controller directly
    chained = args.control_process and uses_observer and args.chain == 'on'
    start = plant_start_parameters(cfg.run.mode, args.clock, names, chained)
    # every node's writers wait for the graph's readers before it says ready
    common['runtime.expect_readers'] = start['runtime.expect_readers']
    plant = {**common, **start}
    if args.clock == 'sim':   # the reference node needs sim time only every 50 ticks
        plant['runtime.clock_period_ticks'] = str(REFERENCE_RESEND_TICKS)
    ours = ['plant', *names] if args.plant == 'sim' else names
    if args.composed:
        modules = ','.join(module_of(n) for n in ours)
        return [NodeSpec('composed', COMPOSED_MODULE, [params_file],
                         {**plant, 'runtime.modules': modules, **realtime(args, 'composed')},
                         may_exit=True)]
    if args.control_process:   # one process for the nodes that are not the robot
        specs = [NodeSpec(CONTROL, COMPOSED_MODULE, [params_file],
                          {**common, 'runtime.modules': ','.join(module_of(n) for n in names),
                           'runtime.chain_state': str(chained).lower(),
                           **realtime(args, CONTROL)})]
    else:
        specs = [NodeSpec(name, module_of(name), [params_file],
                          {**common, **realtime(args, name)}) for name in names]
    if args.plant == 'sim':
        specs.append(NodeSpec('plant', module_of('plant'), [params_file],
                              {**plant, **realtime(args, 'plant')}, may_exit=True))
    return specs


# SCHED_FIFO priorities: the plant's loop above the critical path above the rest.
RT_PRIORITY = {'plant': 80, 'composed': 80, 'observer': 70, 'controller': 70, 'reference': 60,
               'control': 70}
CONTROL = 'control'   # --control-process: reference + observer + controller
GRAPH_NODES = ('plant', 'reference', 'observer', 'controller')


def realtime(args, name: str) -> dict[str, str]:
    """runtime.rt_* of one node process (README "Real-time execution")."""
    on = args.realtime == 'on' or (args.realtime == 'auto' and args.clock == 'wall')
    if not on or name not in RT_PRIORITY:
        return {}
    params = {'runtime.rt_priority': str(RT_PRIORITY[name]), 'runtime.rt_lock_memory': 'true'}
    if args.rt_cpus and name in ('plant', 'composed'):
        params['runtime.rt_cpus'] = args.rt_cpus
    return params


def summarize_external(args, cfg, run_dir: Path, node_names: list[str],
                       wall_time_s: float) -> dict:
    """Summary of a run against an external driver: from the controller's log."""
    ctrl_log = load_node_log(run_dir, 'controller')
    if ctrl_log is None:
        raise RuntimeError('no log from controller; cannot summarize')
    ctrl, ctrl_stats = ctrl_log
    traj = trajectory_from_controller(ctrl, cfg.dt_s)
    if len(traj.t_s) < 2:
        raise RuntimeError('the controller received no measurements from the driver')
    summary = compute_summary(traj, cfg.run, clock=args.clock, wall_time_s=wall_time_s,
                              uses_observer=False)
    summary['plant'] = 'external'
    summary['safety'] = _safety(run_dir, node_names)
    summary['timing'] = {
        'period_ms': {'p50': None, 'p99': None, 'max': None},   # the driver's to measure
        'latency_ms': _pct(ctrl_stats['latency_ms']),           # sample stamp -> command sent
        'deadline_misses': None,
        'messages_rejected': _rejected(run_dir, node_names),
        'ticks_without_command': int(len(ctrl['computed']) - np.count_nonzero(ctrl['computed'])),
        'stale_commands': None,
    }
    return summary


def _safety(run_dir: Path, node_names: list[str]) -> dict:
    """The summary's ``safety`` object from the nodes' end-of-run statistics."""
    # per node, also with --composed (one process, one log per node)
    names = dict.fromkeys([*NODE_NAMES, *node_names])
    stats = {name: (load_node_log(run_dir, name) or ({}, {}))[1] for name in names}
    rejected = {name: s.get('rejected', {}) for name, s in stats.items()}
    return safety_report(stats.get('controller'), stats.get('plant'), rejected)


def _table_view(summary: dict) -> dict:
    """The summary as the table shows it: the safety object by its counts."""
    view = {k: v for k, v in summary.items() if k != 'safety'}
    s = summary.get('safety')
    if s is not None:
        view['safety'] = {
            'verdict': s['verdict'], 'estops': s['estops'], 'safe_stops': len(s['safe_stops']),
            'watchdog_trips': s['watchdog_trips'], 'clamped_commands': s['clamped_commands'],
            'rejected': {n: sum(t.values()) for n, t in s['rejected'].items()}}
        if any(s.get('estop_resets_refused', {}).values()):
            view['safety']['estop_resets_refused'] = s['estop_resets_refused']
    return view


def _rejected(run_dir: Path, node_names: list[str]) -> int:
    total = 0
    # per node, also when several share a process (--composed, --control-process)
    for name in dict.fromkeys([*GRAPH_NODES, *node_names]):
        log = load_node_log(run_dir, name)
        if log is not None:
            total += sum(log[1].get('rejected', {}).values())
    return int(total)


def summarize(args, cfg, run_dir: Path, node_names: list[str]) -> dict:
    plant_log = load_node_log(run_dir, 'plant')
    ctrl_log = load_node_log(run_dir, 'controller')
    if plant_log is None or ctrl_log is None:
        missing = [n for n, log in (('plant', plant_log), ('controller', ctrl_log)) if log is None]
        raise RuntimeError(f'no log from {", ".join(missing)}; cannot summarize')
    (plant, plant_stats), (ctrl, _) = plant_log, ctrl_log
    ticks = int(plant_stats['ticks_completed'])
    uses_observer = cfg.run.mode == 'output_feedback'
    traj, missing = assemble_trajectory(plant, ctrl, ticks, uses_observer,
                                        hold_missing=args.clock == 'wall')
    summary = compute_summary(traj, cfg.run, clock=args.clock,
                              wall_time_s=float(plant_stats['run_wall_s']),
                              uses_observer=uses_observer)
    rejected = _rejected(run_dir, node_names)
    summary['safety'] = _safety(run_dir, node_names)
    summary['timing'] = {
        'period_ms': _pct(plant_stats['period_ms']),
        'latency_ms': _pct(plant_stats['latency_ms']),
        'deadline_misses': int(plant_stats['deadline_misses']),
        'messages_rejected': int(rejected),
        'ticks_without_command': int(missing),
        'stale_commands': int(plant_stats['stale_commands']),
    }
    if ticks < cfg.ticks:
        summary['stable'] = False
        summary['incomplete'] = f'{ticks} of {cfg.ticks} ticks'
    return summary


def _pct(stats: dict) -> dict:
    return {k: stats.get(k) for k in ('p50', 'p99', 'max')}


def run_against_driver(args, cfg, supervisor: Supervisor, progress: Progress,
                       start: float) -> tuple[float, float]:
    """Wait for the driver's first measurement, then run --duration seconds."""
    print(f'bringup: waiting for a driver on /joint_states (clock {args.clock})', flush=True)
    first = None
    while True:
        supervisor.check()
        progress.spin(0.05)
        now = time.monotonic()
        steps = int(progress.values.get('rehab/controller', {}).get('steps', '0'))
        if first is None and steps > 0:
            first = now
            print('bringup: driver connected; control running', flush=True)
        if first is None and now - start > STARTUP_TIMEOUT_S:
            raise RuntimeError(f'no driver published /joint_states within '
                               f'{STARTUP_TIMEOUT_S:.0f} s')
        if first is not None and now - first >= cfg.run.duration_s:
            return first, now - first


def main(argv=None) -> int:
    """Run; a temporary run directory goes away unless the run failed (then it is named)."""
    args = parse_args(argv)
    keep = args.run_dir is not None
    run_dir = args.run_dir or Path(tempfile.mkdtemp(prefix='rehab_run_'))
    run_dir.mkdir(parents=True, exist_ok=True)
    code = 1
    try:
        code = run(args, run_dir)
    except SystemExit as exit_:
        code = exit_.code if isinstance(exit_.code, int) else 1
        raise
    finally:
        # 2 = rejected parameters: nothing ran, the error message says it all
        if not keep and code in (0, 2):
            shutil.rmtree(run_dir, ignore_errors=True)
        elif not keep:
            print(f'bringup: run failed (exit {code}); node logs kept in {run_dir}',
                  file=sys.stderr)
    return code


def run(args: argparse.Namespace, run_dir: Path) -> int:
    try:
        cfg, params_file = build_params(args, run_dir)
    except ConfigError as err:
        fail(f'invalid configuration: {err}')
    env = graph_environment(args.domain_id, localhost_only=not args.open_discovery)
    specs = node_specs(args, cfg, params_file, run_dir)
    # --- --record: the recorder is one more process, the plant waits for it, it stops last
    try:
        recording = BringupRecording.from_args(args, params_file, run_dir)
    except FileExistsError as err:
        fail(str(err))
    if recording is not None:
        recording.expect_in(specs, cfg.run.mode, args.clock)
    # --- end --record
    live = BringupLive.from_args(args, params_file, run_dir)  # --live

    def on_signal(signum, _frame):
        raise Interrupted(signum)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    supervisor = Supervisor(env, run_dir)
    progress = None
    external_wall_s = 0.0     # against a driver: the run's wall time (0 if it never ran)
    code = 0
    print(f'bringup: {cfg.run.mode} / {cfg.run.scenario} / gains {cfg.run.gains} / '
          f'clock {args.clock} / domain {args.domain_id} / logs in {run_dir}'
          f'{"" if args.run_dir else " (removed after a good run; --run-dir DIR keeps them)"}',
          flush=True)
    try:
        if recording is not None:  # --record
            recording.start(env)
        for spec in specs:
            supervisor.start(spec)
        # --live: once time runs.  A viewer subscribed during discovery counts as a
        # reader of /observer/joint_states etc., so a node could announce itself ready
        # before the controller's reader matched, and lockstep would lose sample 0.
        live_pending = live is not None
        if live_pending and args.plant == 'external':
            live.start(env)
            live_pending = False
        progress = Progress(env)
        start = time.monotonic()
        last_print = 0.0
        tty = sys.stderr.isatty()
        if args.plant == 'external':
            _, external_wall_s = run_against_driver(args, cfg, supervisor,
                                                    progress, start)
        plant = supervisor.by_name('composed' if args.composed else 'plant') \
            if args.plant == 'sim' else None
        while plant is not None and plant.poll() is None:
            supervisor.check()
            if recording is not None:  # --record
                recording.check()
            if live_pending and any('time starts' in p.read_text(errors='replace')
                                    for p in run_dir.glob('*.log') if p.stem in
                                    ('plant', 'composed')):
                live.start(env)
                live_pending = False
            if live is not None:  # --live: a dead viewer is reported, the run goes on
                live.check()
            progress.spin(0.05)
            now = time.monotonic()
            if not args.quiet and now - last_print >= (0.5 if tty else 5.0):
                line = progress.line(cfg.dt_s, cfg.ticks)
                if line:
                    sys.stderr.write(('\r' + line + '\x1b[K') if tty else line + '\n')
                    sys.stderr.flush()
                    last_print = now
                elif now - start > STARTUP_TIMEOUT_S:
                    raise RuntimeError(f'graph did not start within {STARTUP_TIMEOUT_S:.0f} s '
                                       f'(see {run_dir}/*.log)')
        if tty and not args.quiet:
            sys.stderr.write('\n')
        supervisor.check()
    except NodeDied as err:
        print(f'\nbringup: error: {err}; stopping the other nodes', file=sys.stderr)
        code = 1
    except Interrupted as err:
        print(f'\nbringup: {err}; stopping the graph', file=sys.stderr)
        code = 130 if err.signum == signal.SIGINT else 143
    except RuntimeError as err:
        print(f'\nbringup: error: {err}', file=sys.stderr)
        code = 1
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        codes = supervisor.stop(order=['plant', 'composed', CONTROL, 'controller',
                                       'observer', 'reference'])
        if recording is not None:  # --record: only now, so it has /rehab/run_info
            codes.update(recording.stop())
        if live is not None:  # --live
            codes.update(live.stop())
        if progress is not None:
            progress.close()
    bad = {n: c for n, c in codes.items() if c not in (0, -2)}
    if code == 0 and bad:
        print(f'bringup: error: nodes exited abnormally: {bad}', file=sys.stderr)
        code = 1
    try:
        if args.plant == 'external':
            summary = summarize_external(args, cfg, run_dir, [s.name for s in specs],
                                         external_wall_s)
        else:
            summary = summarize(args, cfg, run_dir, [s.name for s in specs])
    except (RuntimeError, KeyError, OSError, IndexError, ValueError) as err:
        # e.g. a run interrupted before its first tick has nothing to summarize
        print(f'bringup: no summary: {type(err).__name__}: {err}', file=sys.stderr)
        if recording is not None:  # --record
            recording.report()
        return code or 1
    if recording is not None:  # --record
        recording.add_to_summary(summary)
    add_settle_note(summary, args)
    print(f'graph run ({args.clock} clock): {cfg.run.mode} / {cfg.run.scenario} / '
          f'gains {cfg.run.gains}')
    print(format_summary_table(_table_view(summary)))
    for line in describe(summary['safety']):
        print(f'  safety event: {line}')
    write_summary_json(summary, args.summary_json)
    if code == 0 and exit_code_for(summary['safety']):
        print(f'bringup: safety event(s) during the run (see the summary\'s "safety"); '
              f'exit {SAFETY_EVENT_EXIT}', file=sys.stderr)
        code = SAFETY_EVENT_EXIT
    if args.clock == 'wall' and args.gains == 'paper' and not summary['stable']:
        print('bringup: note: the paper gains are unstable under real latency; the torque '
              'limit kept the robot bounded', file=sys.stderr)
    if recording is not None:  # --record
        recording.report()
    return code


if __name__ == '__main__':
    sys.exit(main())
