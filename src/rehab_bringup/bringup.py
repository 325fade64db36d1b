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

import argparse
import os
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

from rehab_analysis.graph_log import load_node_log
from rehab_analysis.summary import format_summary_table
from rehab_bringup.cli import (
    add_run_arguments,
    add_settle_note,
    config_tree,
    fail,
    write_summary_json,
)
from rehab_bringup.emulated_drives import EMULATOR, bus_overrides, start_emulator
from rehab_bringup.lifecycle import LifecycleManager
from rehab_bringup.live import BringupLive  # --live
from rehab_bringup.monitor import GraphMonitor
from rehab_bringup.nodes import managed_names, node_specs
from rehab_bringup.recording import BringupRecording  # --record
from rehab_bringup.respawn import Respawner, TriggerCaller, describe_outages, outage_report
from rehab_bringup.run_summary import summarize, summarize_external, table_view
from rehab_bringup.supervisor import NodeDied, Supervisor, graph_environment
from rehab_config.errors import ConfigError
from rehab_config.schema import build_config, dump_tree, merge_trees
from rehab_hardware.interface import backend_class
from rehab_node_base.stale_shm import remove_stale_fastdds_files
from rehab_safety.events import SAFETY_EVENT_EXIT, describe, exit_code_for

STARTUP_TIMEOUT_S = 60.0


class Interrupted(Exception):
    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(signal.Signals(signum).name)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='bringup.py', description=__doc__.split('\n')[0])
    add_run_arguments(parser)
    parser.add_argument('--clock', choices=('sim', 'wall'), default='sim',
                        help='sim: deterministic lockstep on /clock (default); '
                             'wall: real-time 1 kHz')
    parser.add_argument('--domain-id', type=int, default=None, metavar='N',
                        help='ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID or 42)')
    parser.add_argument('--open-discovery', action='store_true',
                        help='let DDS discovery leave this host (multi-machine setups)')
    parser.add_argument('--run-dir', type=Path, metavar='DIR',
                        help='keep node logs and the merged parameter file here')
    parser.add_argument('--plant', default='sim', metavar='BACKEND',
                        help='the robot side\'s hardware backend: sim (our simulated robot, '
                             'default), mujoco (the MuJoCo arm, with --effects), canopen '
                             '(CiA 402 drives), or package.module:Class (your own, '
                             'docs/guides/connect-robot.md); external: start everything '
                             'but the robot side and drive your own driver process '
                             '(docs/reference/topics.md, the driver contract)')
    parser.add_argument('--emulate', action='store_true',
                        help='with --plant canopen: start emulated CiA 402 drives as well '
                             '(the simulated arm behind a CANopen bus; no hardware)')
    parser.add_argument('--composed', action='store_true',
                        help='run all nodes in one process on one executor (faster)')
    parser.add_argument('--quiet', action='store_true', help='no progress line')
    parser.add_argument('--no-respawn', action='store_true',
                        help='a node that dies ends the run (default with --clock wall: the '
                             'controller or observer is restarted and the arm held until '
                             'resumed, rehab_bringup.respawn)')
    parser.add_argument('--realtime', choices=('auto', 'on', 'off'),
                        default=os.environ.get('REHAB_REALTIME', 'auto'),
                        help='SCHED_FIFO priority and mlockall for the nodes on the 1 kHz '
                             'path (runtime.rt_*); auto: on with --clock wall (default: '
                             '$REHAB_REALTIME or auto; the tests set off)')
    parser.add_argument('--cpus', default='', metavar='LIST',
                        help='CPU affinity of every node process, e.g. 1 (runtime.rt_cpus; '
                             'with or without --realtime; --rt-cpus wins for the plant). '
                             'A lockstep is one chain of hops: on one CPU no hop wakes the '
                             'other CPU')
    parser.add_argument('--rt-cpus', default='', metavar='LIST',
                        help='with --realtime: pin the plant to these CPUs, e.g. 1 '
                             '(runtime.rt_cpus; default: any CPU)')
    BringupRecording.add_argument(parser)  # --record
    BringupLive.add_argument(parser)  # --live
    return parser


def parse_args(argv=None) -> argparse.Namespace:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.emulate and args.plant != 'canopen':
        parser.error('--emulate emulates CANopen drives: it needs --plant canopen')
    if args.plant != 'external':
        try:
            backend_class(args.plant)
        except ValueError as err:
            parser.error(f'--plant: {err}')
    if args.realtime not in ('auto', 'on', 'off'):
        parser.error(f'REHAB_REALTIME: expected auto, on or off, got {args.realtime!r}')
    if args.domain_id is None:
        args.domain_id = int(os.environ.get('ROS_DOMAIN_ID', '42'))
    # Fast DDS takes 0..232 on Linux; 0..101 keeps clear of the ephemeral ports.
    if not 0 <= args.domain_id <= 232:
        parser.error(f'--domain-id: expected 0..232 (0..101 is safest), got {args.domain_id}')
    return args


def build_params(args: argparse.Namespace, run_dir: Path):
    """Validate everything before any node starts; write one merged parameter file."""
    tree = config_tree(args, wall_clock=args.clock == 'wall')
    if args.emulate:       # the emulated drives' own bus (rehab_bringup.emulated_drives)
        tree = merge_trees(tree, bus_overrides(args.domain_id))
    cfg = build_config(tree)
    if args.plant == 'mujoco' and cfg.run.latency_ms:
        raise ConfigError(f'run.latency_ms (--latency-ms): with --plant mujoco expected 0, '
                          f'got {cfg.run.latency_ms} (a driver applies each command at '
                          f'once; the latency is emulated by the simulated plant only)')
    return cfg, dump_tree(tree, run_dir / 'params.yaml')


def run_against_driver(args, cfg, supervisor: Supervisor, progress: GraphMonitor,
                       start: float) -> tuple[float, float]:
    """Wait for the driver's first measurement, then run --duration seconds."""
    first = None
    while True:
        supervisor.check()
        progress.spin_for(0.05)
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


def respawner_for(args, cfg, supervisor: Supervisor, manager, progress) -> Respawner | None:
    """The respawn of a dead controller or observer (rehab_bringup.respawn): with the
    wall clock and our robot side in its own process, unless --no-respawn."""
    if args.no_respawn or args.clock != 'wall' or args.plant == 'external' or args.composed:
        return None
    call = TriggerCaller(progress.node, progress.spin_for, ('/plant/hold', '/plant/resume'))
    supervisor.respawner = Respawner(
        supervisor, manager, call, progress.node.get_node_names, cfg.safety.outage,
        log=lambda m: print(m, file=sys.stderr, flush=True))
    return supervisor.respawner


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
            what = 'interrupted' if code in (130, 143) else f'run failed (exit {code})'
            print(f'bringup: {what}; node logs kept in {run_dir}', file=sys.stderr)
    return code


def run(args: argparse.Namespace, run_dir: Path) -> int:
    try:
        cfg, params_file = build_params(args, run_dir)
    except ConfigError as err:
        fail(f'invalid configuration: {err}')
    env = graph_environment(args.domain_id, localhost_only=not args.open_discovery)
    specs = node_specs(args, cfg, params_file, run_dir)
    if args.plant == 'external':   # the driver may publish already: connect in the background
        for spec in specs:
            spec.parameters['runtime.activation_wait'] = 'false'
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
    respawner = None
    external_wall_s = 0.0     # against a driver: the run's wall time (0 if it never ran)
    code = 0
    print(f'bringup: {cfg.run.mode} / {cfg.run.scenario} / gains {cfg.run.gains} / '
          f'clock {args.clock} / domain {args.domain_id} / logs in {run_dir}'
          f'{"" if args.run_dir else " (removed after a good run; --run-dir DIR keeps them)"}',
          flush=True)
    # before any participant of the run exists (rehab_node_base.stale_shm: a dead
    # process's half-made port hangs every later node that gets its participant id)
    stale = remove_stale_fastdds_files()
    if stale.removed:
        print(f'bringup: {stale.line()}', flush=True)
    try:
        if recording is not None:  # --record
            recording.start(env)
        if args.emulate:           # the drives are up before the robot side opens the bus
            start_emulator(supervisor, params_file, run_dir)
        for spec in specs:
            supervisor.start(spec)
        # --live: once time runs.  A viewer subscribed during discovery counts as a
        # reader of /observer/joint_states etc., so a node's activation could see its
        # readers before the controller's reader matched, and lockstep would lose
        # sample 0.
        live_pending = live is not None
        progress = GraphMonitor(env)
        manager = LifecycleManager(progress.node, progress.spin_for, lambda: (
            supervisor.check(), recording is not None and recording.check()),
            call_timeout_s=STARTUP_TIMEOUT_S + 15.0)
        managed = managed_names(specs) + (
            ['recorder'] if recording is not None and not recording.in_process else [])
        if args.plant == 'external':   # then run_against_driver waits for its samples
            print(f'bringup: waiting for a driver on /joint_states (clock {args.clock})',
                  flush=True)
        manager.bring_up(managed)
        respawner = respawner_for(args, cfg, supervisor, manager, progress)
        if live_pending and args.plant == 'external':
            live.start(env)
            manager.bring_up(['live'])
            live_pending = False
        start = time.monotonic()
        last_print = 0.0
        tty = sys.stderr.isatty()
        if args.plant == 'external':
            _, external_wall_s = run_against_driver(args, cfg, supervisor,
                                                    progress, start)
        plant = supervisor.by_name('composed' if args.composed else 'plant') \
            if args.plant != 'external' else None
        while plant is not None and plant.poll() is None:
            supervisor.check()
            if recording is not None:  # --record
                recording.check()
            if live_pending:   # time runs: the plant is active
                live.start(env)
                manager.bring_up(['live'])
                live_pending = False
            if live is not None:  # --live: a dead viewer is reported, the run goes on
                live.check()
            progress.spin_for(0.05)
            now = time.monotonic()
            if not args.quiet and now - last_print >= (0.5 if tty else 5.0):
                line = progress.line(cfg.dt_s, cfg.ticks)
                if line:
                    sys.stderr.write(('\r' + line + '\x1b[K') if tty else line + '\n')
                    sys.stderr.flush()
                    last_print = now
                elif line is None and now - start > STARTUP_TIMEOUT_S:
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
        codes = supervisor.stop(order=['plant', 'composed', EMULATOR, 'controller',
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
            summary = summarize(args, cfg, run_dir, [s.name for s in specs],
                                {**supervisor.teardown_hangs, **(
                                    recording.supervisor.teardown_hangs
                                    if recording is not None and recording.supervisor
                                    else {})})
    except (RuntimeError, KeyError, OSError, IndexError, ValueError) as err:
        # e.g. a run interrupted before its first tick has nothing to summarize
        print(f'bringup: no summary: {type(err).__name__}: {err}', file=sys.stderr)
        if recording is not None:  # --record
            recording.report()
        return code or 1
    if recording is not None:  # --record
        recording.add_to_summary(summary)
    if respawner is not None and respawner.outages:
        plant_log = load_node_log(run_dir, 'plant')
        summary['outages'] = outage_report(respawner.outages, plant_log[1].get('outages')
                                           if plant_log else None, cfg.dt_s)
    add_settle_note(summary, args, cfg)
    print(f'graph run ({args.clock} clock): {cfg.run.mode} / {cfg.run.scenario} / '
          f'gains {cfg.run.gains}')
    print(format_summary_table(table_view(summary)))
    for line in describe(summary['safety']):
        print(f'  safety event: {line}')
    for line in describe_outages(summary.get('outages', [])):
        print(f'  {line}')
    write_summary_json(summary, args.summary_json)
    if code == 0 and exit_code_for(summary['safety']):
        print(f'bringup: safety event(s) during the run (see the summary\'s "safety"); '
              f'exit {SAFETY_EVENT_EXIT}', file=sys.stderr)
        code = SAFETY_EVENT_EXIT
    if args.clock == 'wall' and cfg.run.gains == 'paper' and not summary['stable']:
        print('bringup: note: the paper gains are unstable under real latency; the torque '
              'limit kept the robot bounded', file=sys.stderr)
    if recording is not None:  # --record
        recording.report()
    else:
        print('bringup: no bag kept (--record [DIR] records every topic for analyze.py)')
    return code


if __name__ == '__main__':
    sys.exit(main())
