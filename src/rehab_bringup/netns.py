"""Two "hosts" on one machine: network namespaces joined by a veth pair (root only).

Used by tests/test_split_hosts.py and bench/split_latency.py to run the plant as
the robot PC in one namespace and bringup as the control PC in the other, with DDS
discovery over the subnet (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET), as two machines on
a dedicated wire would.  Everything created is removed on exit, also on failure.

    with TwoHosts('rehab-safety-') as hosts:
        robot = hosts.popen('robot', [...], env)
"""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

__all__ = ['TwoHosts', 'netns_unavailable', 'run_split']

SUBNET = '10.231.{}.{}'


def netns_unavailable() -> str | None:
    """Why two namespaces cannot be made here (None when they can)."""
    if shutil.which('ip') is None:
        return 'the ip command (iproute2) is not installed'
    if os.geteuid() != 0:
        return 'creating network namespaces needs root'
    probe = f'rehab-probe-{os.getpid()}'
    result = subprocess.run(['ip', 'netns', 'add', probe], capture_output=True, text=True)
    if result.returncode != 0:
        return f'ip netns add is not permitted here: {result.stderr.strip()}'
    subprocess.run(['ip', 'netns', 'del', probe], capture_output=True)
    return None


def _ip(*args: str) -> None:
    result = subprocess.run(['ip', *args], capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f'ip {" ".join(args)}: {result.stderr.strip()}')


class TwoHosts:
    """Namespaces ``<prefix>robot-<pid>`` and ``<prefix>control-<pid>`` on a veth /24."""

    def __init__(self, prefix: str):
        tag = os.getpid() % 100_000
        self.names = {'robot': f'{prefix}robot-{tag}', 'control': f'{prefix}control-{tag}'}
        self.address = {'robot': SUBNET.format(tag % 250, 1),
                        'control': SUBNET.format(tag % 250, 2)}
        self._veth = (f'rsr{tag}', f'rsc{tag}')
        self.procs: list[subprocess.Popen] = []

    def __enter__(self) -> TwoHosts:
        try:
            for ns in self.names.values():
                _ip('netns', 'add', ns)
            robot_if, control_if = self._veth
            _ip('link', 'add', robot_if, 'type', 'veth', 'peer', 'name', control_if)
            for role, ifname in (('robot', robot_if), ('control', control_if)):
                ns = self.names[role]
                _ip('link', 'set', ifname, 'netns', ns)
                _ip('-n', ns, 'addr', 'add', f'{self.address[role]}/24', 'dev', ifname)
                _ip('-n', ns, 'link', 'set', ifname, 'up')
                _ip('-n', ns, 'link', 'set', 'lo', 'up')
        except Exception:
            self.close()
            raise
        return self

    def popen(self, role: str, cmd: list[str], env: dict[str, str], log: Path,
              cwd: Path | None = None) -> subprocess.Popen:
        """Start ``cmd`` inside the namespace of ``role``; stdout+stderr to ``log``."""
        out = open(log, 'w')  # noqa: SIM115 - closed with the process in close()
        proc = subprocess.Popen(['ip', 'netns', 'exec', self.names[role], *cmd], env=env,
                                stdout=out, stderr=subprocess.STDOUT, text=True, cwd=cwd,
                                start_new_session=True)
        proc._rehab_log = out  # type: ignore[attr-defined]
        self.procs.append(proc)
        return proc

    def close(self) -> None:
        """Stop what we started (SIGTERM, then SIGKILL), then delete both namespaces."""
        for proc in self.procs:
            if proc.poll() is None:
                proc.terminate()
        for proc in self.procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            proc._rehab_log.close()  # type: ignore[attr-defined]
        for ns in self.names.values():
            subprocess.run(['ip', 'netns', 'del', ns], capture_output=True)

    def __exit__(self, *exc) -> None:
        self.close()

    def exist(self) -> list[str]:
        """The namespaces of ours that still exist (for the cleanup check)."""
        listed = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True).stdout
        return [ns for ns in self.names.values() if ns in listed]


def run_split(hosts: TwoHosts, work: Path, domain_id: int, duration_s: float = 5.0,
              latency_ms: float = 0.0, mode: str = 'output_feedback',
              timeout_s: float = 180.0) -> dict:
    """The simulated plant as the robot PC, bringup --plant external as the control PC.

    The robot side runs ``rehab_robot.node`` (wall clock, deployment gains' mode) with
    ``run.latency_ms`` = ``latency_ms`` (the graph's own latency emulation: tc netem is
    not available in this kernel); the control side runs ``bringup.py --plant external
    --open-discovery --composed``.  Both discover each other over the veth subnet.
    Returns bringup's exit code, its summary and output, and the plant's statistics.
    """
    import json
    import sys
    import time
    root = Path(__file__).resolve().parents[2]
    work.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
    env.pop('ROS_LOCALHOST_ONLY', None)
    plant_dir = work / 'robot'
    plant_params = {'runtime.clock': 'wall', 'runtime.log_dir': str(plant_dir),
                    'run.mode': mode, 'run.gains': 'deployment',
                    'run.duration_s': duration_s + 60.0, 'run.latency_ms': latency_ms,
                    'runtime.expect_readers': '/joint_states=2'}
    cmd = [sys.executable, '-m', 'rehab_robot.node', '--ros-args',
           '--params-file', str(root / 'config' / 'rehab.yaml'),
           '--params-file', str(root / 'config' / 'scenarios.yaml')]
    for key, value in plant_params.items():
        cmd += ['-p', f'{key}:={value}']
    plant = hosts.popen('robot', cmd, env, work / 'robot.log', cwd=root)
    summary_path = work / 'summary.json'
    control = hosts.popen('control', [
        sys.executable, str(root / 'scripts' / 'bringup.py'), '--plant', 'external',
        '--clock', 'wall', '--open-discovery', '--composed', '--mode', mode,
        '--duration', str(duration_s), '--settle', str(min(3.0, duration_s / 2)),
        '--quiet', '--domain-id', str(domain_id), '--run-dir', str(work / 'control'),
        '--summary-json', str(summary_path)], env, work / 'control.log', cwd=root)
    deadline = time.monotonic() + timeout_s
    while control.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    if control.poll() is None:
        control.terminate()
        control.wait(timeout=30)
    plant.send_signal(2)                       # SIGINT: the plant writes its statistics
    try:
        plant.wait(timeout=30)
    except subprocess.TimeoutExpired:
        plant.kill()
        plant.wait()
    stats_path = plant_dir / 'plant.json'
    return {'returncode': control.returncode,
            'summary': json.loads(summary_path.read_text()) if summary_path.exists() else None,
            'plant': json.loads(stats_path.read_text()) if stats_path.exists() else None,
            'control_log': (work / 'control.log').read_text(),
            'robot_log': (work / 'robot.log').read_text()}
