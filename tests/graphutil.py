"""Helpers for tests that start the real graph: processes talking over Fast DDS.

Every test passes its own ROS_DOMAIN_ID and keeps discovery on localhost, and
checks that it leaves no process behind.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYTHON = sys.executable


def graph_env(domain_id: int) -> dict[str, str]:
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_LOCALHOST_ONLY', None)
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('REHAB_REALTIME', 'off')   # real-time settings off in tests (issue 8)
    return env


def run_script(script: str, args: list, domain_id: int = 0, timeout: float = 120.0,
               cwd: Path = ROOT) -> subprocess.CompletedProcess:
    """Run scripts/<script>; ``domain_id`` only matters for scripts that use DDS."""
    cmd = [PYTHON, str(ROOT / 'scripts' / script), *map(str, args)]
    proc = subprocess.Popen(cmd, env=graph_env(domain_id), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=cwd)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        # SIGTERM first: bringup then stops its nodes; a SIGKILL would orphan them
        # (they run in their own sessions) and they would disturb the next test.
        proc.terminate()
        try:
            proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
        raise
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def start_script(script: str, args: list, domain_id: int, cwd: Path = ROOT,
                 merge_stderr: bool = False) -> subprocess.Popen:
    return subprocess.Popen([PYTHON, str(ROOT / 'scripts' / script), *map(str, args)],
                            env=graph_env(domain_id), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT if merge_stderr else subprocess.PIPE,
                            text=True, cwd=cwd)


def start_node(module: str, domain_id: int, params: dict[str, str] | None = None,
               params_files: list[Path] | None = None) -> subprocess.Popen:
    cmd = [PYTHON, '-m', module, '--ros-args']
    for f in params_files or [ROOT / 'config' / 'rehab.yaml', ROOT / 'config' / 'scenarios.yaml']:
        cmd += ['--params-file', str(f)]
    for k, v in (params or {}).items():
        cmd += ['-p', f'{k}:={v}']
    return subprocess.Popen(cmd, env=graph_env(domain_id), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, cwd=ROOT)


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
    import signal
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


def stop(proc: subprocess.Popen, timeout: float = 15.0) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def load_json(path: Path) -> dict:
    return json.loads(Path(path).read_text())


def assert_summaries_equal(offline: dict, graph: dict, rel: float = 1e-9) -> None:
    """Every metric of the offline summary, except clock and wall time, equal in graph."""
    skip = {'clock', 'wall_time_s', 'real_time_factor'}
    for key, expected in offline.items():
        if key in skip:
            continue
        actual = graph[key]
        exp_list = expected if isinstance(expected, list) else [expected]
        act_list = actual if isinstance(actual, list) else [actual]
        assert len(exp_list) == len(act_list), key
        for e, a in zip(exp_list, act_list, strict=True):
            if isinstance(e, float):
                assert abs(e - a) <= rel * max(abs(e), 1e-300), (key, e, a)
            else:
                assert e == a, (key, e, a)


class RosTester:
    """A real rclpy node inside the test process, on its own domain and context."""

    def __init__(self, domain_id: int, name: str = 'tester'):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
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
    """SIGINT (clean shutdown, logs written) and return the output."""
    import signal
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out or ''


def wait_for_text(path: Path, text: str, timeout: float = 60.0) -> None:
    """Until ``text`` appears in the file at ``path`` (e.g. 'time starts' in plant.log)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text(errors='replace'):
            return
        time.sleep(0.05)
    raise AssertionError(f'{text!r} not in {path} after {timeout} s')
