"""Helpers for tests that start the real graph: processes talking over Fast DDS.

Every test takes its own ROS_DOMAIN_ID from :func:`new_domain_id`, keeps discovery
on localhost, stops what it started with :func:`stop` (SIGTERM, then SIGKILL of the
process group and of anything left that names the run) and checks that it leaves no
process behind.
"""
from __future__ import annotations

import fcntl
import itertools
import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYTHON = sys.executable

# ------------------------------------------------------------------ ROS domains
# A test run claims a block of DOMAIN_BLOCK domain ids (one lock file per block, held
# while pytest runs), so suites that run at the same time, by other engineers or CI,
# never share a domain.  REHAB_TEST_DOMAIN_BASE=<n> takes ids n .. n+7 instead,
# without a lock.  Blocks lie in 1..101, the range whose DDS ports stay below the
# ephemeral ones, and avoid the scripts' defaults (bringup 42, reproduce_paper 80-88,
# benchmark_graph 90, soak 95) and domain 0, every ad-hoc run's default.
DOMAIN_BLOCK = 8
_BLOCK_BASES = (1, 9, 51, 17, 25, 33, 43, 59, 67)
_LOCK_DIR = Path('/tmp/rehab-test-domains')
_claimed: list[int] = []              # this run's base, once claimed
_locks: list = []                     # held until this process exits
_next_offset = itertools.count()


def _claim_domain_block(wait_s: float = 600.0) -> int:
    if os.environ.get('REHAB_TEST_DOMAIN_BASE'):
        return int(os.environ['REHAB_TEST_DOMAIN_BASE'])
    _LOCK_DIR.mkdir(exist_ok=True)
    deadline = time.monotonic() + wait_s
    while True:
        for base in _BLOCK_BASES:
            lock = (_LOCK_DIR / f'{base}.lock').open('w')
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                lock.close()
                continue
            _locks.append(lock)
            return base
        if time.monotonic() > deadline:
            raise RuntimeError(f'every block of test domains is in use (locks in '
                               f'{_LOCK_DIR}); set REHAB_TEST_DOMAIN_BASE')
        time.sleep(1.0)


def new_domain_id() -> int:
    """A ROS domain for one test: the next id of this run's block, round robin."""
    if not _claimed:
        _claimed.append(_claim_domain_block())
    return _claimed[0] + next(_next_offset) % DOMAIN_BLOCK


def graph_env(domain_id: int) -> dict[str, str]:
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_LOCALHOST_ONLY', None)
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('REHAB_REALTIME', 'off')   # real-time settings off in tests (issue 8)
    return env


def _marker(args: list) -> str | None:
    """The run's directory (``--run-dir`` or ``--out``): every node's command line names it."""
    args = [str(a) for a in args]
    for flag in ('--run-dir', '--out'):
        if flag in args[:-1]:
            return args[args.index(flag) + 1]
    return None


def run_script(script: str, args: list, domain_id: int = 0, timeout: float = 120.0,
               cwd: Path = ROOT, realtime_priority: int | None = None
               ) -> subprocess.CompletedProcess:
    """Run scripts/<script>; ``domain_id`` only matters for scripts that use DDS."""
    proc = start_script(script, args, domain_id, cwd, realtime_priority=realtime_priority)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        stop(proc, _marker(args))
        raise
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def start_script(script: str, args: list, domain_id: int, cwd: Path = ROOT,
                 merge_stderr: bool = False, realtime_priority: int | None = None
                 ) -> subprocess.Popen:
    """scripts/<script> in a session of its own (so :func:`stop` can kill its group);
    with ``realtime_priority``, under SCHED_FIFO (its children inherit it)."""
    return subprocess.Popen([PYTHON, str(ROOT / 'scripts' / script), *map(str, args)],
                            env=graph_env(domain_id), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT if merge_stderr else subprocess.PIPE,
                            text=True, cwd=cwd, start_new_session=True,
                            preexec_fn=_scheduler(realtime_priority))


def _scheduler(priority: int | None):
    if priority is None:
        return None
    return lambda: os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))


def realtime_permitted() -> bool:
    """Whether this user may run processes under SCHED_FIFO (root, or CAP_SYS_NICE)."""
    probe = subprocess.run([PYTHON, '-c', 'import os; os.sched_setscheduler(0, os.SCHED_FIFO, '
                            'os.sched_param(1))'], capture_output=True)
    return probe.returncode == 0


def realtime_flag() -> str:
    """bringup's ``--realtime`` for a wall-clock test: on where the OS permits it."""
    return 'on' if realtime_permitted() else 'off'


def start_node(module: str, domain_id: int, params: dict[str, str] | None = None,
               params_files: list[Path] | None = None) -> subprocess.Popen:
    cmd = [PYTHON, '-m', module, '--ros-args']
    for f in params_files or [ROOT / 'config' / 'rehab.yaml', ROOT / 'config' / 'scenarios.yaml']:
        cmd += ['--params-file', str(f)]
    for k, v in (params or {}).items():
        cmd += ['-p', f'{k}:={v}']
    return subprocess.Popen(cmd, env=graph_env(domain_id), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, cwd=ROOT,
                            start_new_session=True)


def wait_until_connected(proc: subprocess.Popen, timeout: float = 20.0) -> None:
    """Block until a node started by :func:`start_node` logs 'connected': it matched
    every endpoint it waits for (ours too) and handles input from now on.  Seeing its
    endpoints from our side is not enough: discovery is two one-way exchanges, and a
    sample sent before the node matched us is dropped.  The output read here is kept
    and returned by :func:`stop` with the rest."""
    fd = proc.stdout.fileno()     # raw reads: nothing is left in Python's buffer
    seen = b''
    deadline = time.monotonic() + timeout
    while b': connected' not in seen:
        left = deadline - time.monotonic()
        if left <= 0 or proc.poll() is not None:
            proc.early_output = seen.decode(errors='replace')
            raise AssertionError(f'the node did not log "connected" within {timeout:g} s '
                                 f'(exit code {proc.poll()}); its output:\n'
                                 f'{proc.early_output[-3000:]}')
        if select.select([fd], [], [], min(left, 0.1))[0]:
            seen += os.read(fd, 65536)
    proc.early_output = seen.decode(errors='replace')


def run_node_to_exit(module: str, domain_id: int, params: dict[str, str],
                     timeout: float = 60.0) -> tuple[int, str]:
    """Start a node that is expected to exit by itself (a refused config): its exit
    code and output; stopped (and its group killed) if it does not."""
    proc = start_node(module, domain_id, params)
    try:
        out, _ = proc.communicate(timeout=timeout)
    finally:
        stop(proc)
    return proc.returncode, out


def processes_mentioning(text: str) -> list[tuple[int, str]]:
    """(pid, command line) of live processes that mention ``text`` (e.g. a run dir)."""
    out = []
    for pid in os.listdir('/proc'):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            cmdline = Path(f'/proc/{pid}/cmdline').read_bytes().replace(b'\0', b' ').decode()
        except OSError:
            continue
        if text in cmdline:
            out.append((int(pid), cmdline))
    return out


def kill_9(marker: str, module: str) -> int:
    """SIGKILL the one process running ``python -m <module>`` whose command line
    mentions ``marker`` (a run or bag directory); return its pid."""
    victims = [pid for pid, cmd in processes_mentioning(marker) if f'-m {module} ' in cmd]
    assert len(victims) == 1, victims
    os.kill(victims[0], signal.SIGKILL)
    return victims[0]


def wait_no_processes(text: str, timeout: float = 10.0) -> list[tuple[int, str]]:
    deadline = time.monotonic() + timeout
    left = processes_mentioning(text)
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = processes_mentioning(text)
    return left


def stop(proc: subprocess.Popen, marker: str | None = None, timeout: float = 30.0,
         first: int = signal.SIGTERM) -> str:
    """Stop a process started here and everything it started; return its output.

    ``first`` (SIGTERM: bringup then stops its nodes in order; SIGINT for a node) and
    ``timeout`` s to exit, then SIGKILL of its process group.  bringup's nodes run in
    sessions of their own, so whatever still names ``marker`` (the run directory) is
    killed too: nothing is left to disturb the next test.
    """
    def kill_the_rest() -> None:
        for pid, _cmd in processes_mentioning(marker) if marker is not None else []:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    out = ''
    try:
        if proc.poll() is None:
            proc.send_signal(first)
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        kill_the_rest()              # before reading on: a survivor may hold the pipe
        try:
            out, _ = proc.communicate(timeout=10.0)
        except subprocess.TimeoutExpired:
            proc.wait()
    finally:
        kill_the_rest()
    return getattr(proc, 'early_output', '') + (out or '')


def load_json(path: Path) -> dict:
    return json.loads(Path(path).read_text())


def assert_same_summary(expected: dict, actual: dict, skip: tuple[str, ...] = ()) -> None:
    """Every key of ``expected`` but ``skip`` equal in ``actual`` (one tolerance for all:
    rehab_analysis.summary.SUMMARY_REL)."""
    from rehab_analysis.summary import summary_differences
    differences = summary_differences(expected, actual, skip=skip)
    assert not differences, differences


class RosTester:
    """A real rclpy node inside the test process, on its own domain and context."""

    def __init__(self, domain_id: int, name: str = 'tester'):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from rehab_node_base.stale_shm import remove_stale_fastdds_files
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        remove_stale_fastdds_files()   # as every node process does before its participant
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list] = {}

    def collect(self, msg_type, topic: str, qos=None):
        from rehab_msgs_py import topics
        self.received.setdefault(topic, [])
        self.node.create_subscription(msg_type, topic, self.received[topic].append,
                                      qos or topics.QOS_DATA)
        return self.received[topic]

    def publisher(self, msg_type, topic: str, qos=None):
        from rehab_msgs_py import topics
        return self.node.create_publisher(msg_type, topic, qos or topics.QOS_DATA)

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=min(0.01, max(deadline - time.monotonic(), 0)))

    def spin_until(self, predicate, timeout: float = 20.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return predicate()

    def wait_for_subscribers(self, pub, n: int = 1, timeout: float = 20.0) -> bool:
        return self.spin_until(lambda: pub.get_subscription_count() >= n, timeout)

    def close(self) -> None:
        self.node.destroy_node()
        self.executor.shutdown()
        self.rclpy.shutdown(context=self.context)


def diagnostics_of(msgs: list, node: str) -> dict[str, str]:
    """The newest /diagnostics key/values of ``rehab/<node>``."""
    for msg in reversed(msgs):
        for status in msg.status:
            if status.name == f'rehab/{node}':
                return {kv.key: kv.value for kv in status.values}
    return {}


def interrupt(proc: subprocess.Popen, timeout: float = 15.0) -> str:
    """SIGINT (a node's clean shutdown, logs written), then :func:`stop`'s SIGKILL."""
    return stop(proc, timeout=timeout, first=signal.SIGINT)


def start_bringup_until_running(run_dir: Path, domain_id: int, extra: list = (),
                                cwd: Path = ROOT, merge_stderr: bool = False
                                ) -> subprocess.Popen:
    """bringup of a 60 s lockstep run, returned once its time runs (plant.log says so)."""
    proc = start_script('bringup.py', ['--duration', '60', '--settle', '1', '--quiet',
                                       '--domain-id', domain_id, '--run-dir', run_dir, *extra],
                        domain_id, cwd, merge_stderr)
    try:
        wait_for_text(run_dir / 'plant.log', 'time starts')
    except BaseException:
        stop(proc, str(run_dir))
        raise
    return proc


def wait_for_bytes(where: Path, size: int, proc: subprocess.Popen | None = None,
                   timeout: float = 120.0) -> None:
    """Until the .mcap files under ``where`` hold ``size`` bytes (flushed every 0.5 s);
    fails at once if ``proc`` (the bringup that records) has exited."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if sum(p.stat().st_size for p in Path(where).rglob('*.mcap')) >= size:
            return
        assert proc is None or proc.poll() is None, f'exited with {proc.returncode}'
        time.sleep(0.1)
    raise AssertionError(f'no {size} bytes recorded under {where} after {timeout} s')


def wait_for_text(path: Path, text: str, timeout: float = 60.0) -> None:
    """Until ``text`` appears in the file at ``path`` (e.g. 'time starts' in plant.log)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text(errors='replace'):
            return
        time.sleep(0.05)
    raise AssertionError(f'{text!r} not in {path} after {timeout} s')


def assert_run_ok(result: subprocess.CompletedProcess, summary_path: Path,
                  allow_stops: bool = False) -> None:
    """bringup finished: exit 0, or exit 3 (a safety event) when the only events were
    watchdog trips during the run, which a wall-clock run on this shared 2-core machine
    can have; a stop (limit, fault, second publisher) is accepted only with
    ``allow_stops`` (tests about something else than control, e.g. recording)."""
    if result.returncode == 3:
        summary = load_json(summary_path)
        safety = summary['safety']
        kinds = {e['kind'] for e in safety['events']}
        # the plant ending its run is no fault: no trip may come after the last tick
        after_end = [e for e in safety['events']
                     if e['t_s'] is not None and e['t_s'] > summary['duration_s']]
        assert after_end == [], after_end
        if not allow_stops:
            assert kinds <= {'command_watchdog', 'measurement_watchdog'}, \
                [e for e in safety['events'] if 'watchdog' not in e['kind']][:5]
        print(f"bringup exit 3, watchdog trips only: {safety['watchdog_trips']}")
        return
    assert result.returncode == 0, result.stdout + result.stderr


def wall_clock_until_stable(tmp_path: Path, domain_id: int, args: list,
                            timeout: float = 120.0) -> tuple[dict, list[dict]]:
    """``bringup.py --clock wall ARGS`` (the real-time settings where the OS permits
    them), made a second time only when the first run was not stable, or stopped, and
    also did not keep time (more than 1 % of its ticks late or without a command: a
    stall of the loaded machine, whose watchdogs command 0 N m).  Whether the loop keeps
    time is the benchmarks' to measure.  Returns the last run's summary and every
    attempt's figures; the caller asserts stability."""
    realtime = realtime_flag()
    attempts: list[dict] = []
    for attempt in range(2):
        run_dir, out = tmp_path / f'run{attempt}', tmp_path / f's{attempt}.json'
        result = run_script('bringup.py', [
            '--clock', 'wall', '--realtime', realtime, '--quiet', '--domain-id', domain_id,
            '--run-dir', run_dir, '--summary-json', out, *args], domain_id, timeout)
        # a starved loop may end in a (correct) safety stop; then it did not keep time
        assert_run_ok(result, out, allow_stops=True)
        assert wait_no_processes(str(run_dir)) == []
        summary = load_json(out)
        stops = [e for e in summary['safety']['events'] if 'watchdog' not in e['kind']]
        timing = summary['timing']
        late = timing['deadline_misses'] + timing['ticks_without_command']
        kept_time = late <= 0.01 * summary['ticks']
        attempts.append({'stable': summary['stable'], 'kept_time': kept_time,
                         'deadline_misses': timing['deadline_misses'],
                         'ticks_without_command': timing['ticks_without_command'],
                         'period_ms': timing['period_ms'],
                         'rms_error_rad': summary['rms_error_rad'], 'stops': stops})
        if (summary['stable'] and not stops) or kept_time:
            break
    print(f'wall-clock attempts: {attempts}')
    return summary, attempts
