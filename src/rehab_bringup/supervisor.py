"""Start, watch and stop the node processes of one graph (what `ros2 launch` would do).

Each node is its own OS process in its own session, so a Ctrl-C at the terminal
reaches only bringup, which then stops the nodes in order.  Nothing is left behind:
every child gets SIGINT, then SIGTERM, then SIGKILL, with deadlines.  If bringup itself
is killed (kill -9, no chance to clean up), the kernel sends each node SIGTERM
(PR_SET_PDEATHSIG), and the nodes shut down as on any SIGTERM.
"""
from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from rehab_config.schema import RUNTIME_PREFIX, runtime_params
from rehab_node_base.exit_protocol import STACK_DUMP_SIGNAL, read_done_code

__all__ = ['NodeSpec', 'NodeProcess', 'Supervisor', 'graph_environment', 'NodeDied']


class NodeDied(RuntimeError):
    """A node exited when it should not have; the message names it."""

    def __init__(self, name: str, code: int | None, detail: str = ''):
        self.name, self.code = name, code
        how = 'was killed by signal ' + str(-code) if code is not None and code < 0 \
            else f'exited with code {code}'
        super().__init__(f'node "{name}" {how}{": " + detail if detail else ""}')


@dataclass
class NodeSpec:
    name: str
    module: str                                    # python -m <module>
    params_files: list[Path]
    parameters: dict[str, str] = field(default_factory=dict)   # -p key:=value
    may_exit: bool = False                          # exiting 0 means "done", not "died"


def graph_environment(domain_id: int, localhost_only: bool = True) -> dict[str, str]:
    """Environment for every node: own domain, discovery kept on this host."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST' if localhost_only else 'SUBNET'
    env.pop('ROS_LOCALHOST_ONLY', None)             # deprecated in Jazzy
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env['PYTHONUNBUFFERED'] = '1'
    return env


PR_SET_PDEATHSIG = 1     # linux/prctl.h


def _terminate_with_parent(parent_pid: int):
    """A preexec_fn: the child gets SIGTERM when the process that started it dies
    (Linux prctl PR_SET_PDEATHSIG; elsewhere nothing), and exits at once if that
    happened before the call."""
    libc = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith('linux') else None

    def preexec() -> None:
        if libc is None:
            return
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        if os.getppid() != parent_pid:
            os._exit(1)
    return preexec


class NodeProcess:
    def __init__(self, spec: NodeSpec, env: dict[str, str], log_dir: Path):
        self.spec = spec
        # the nodes read runtime.* unchecked: check it here, before the start, parsing
        # each value as YAML the way rcl parses `-p key:=value`
        runtime_params({k[len(RUNTIME_PREFIX):]: yaml.safe_load(str(v))
                        for k, v in spec.parameters.items() if k.startswith(RUNTIME_PREFIX)})
        cmd = [sys.executable, '-m', spec.module, '--ros-args']
        for f in spec.params_files:
            cmd += ['--params-file', str(f)]
        for key, value in spec.parameters.items():
            cmd += ['-p', f'{key}:={value}']
        self.cmd = cmd
        self.stderr_path = log_dir / f'{spec.name}.log'
        self._log = self.stderr_path.open('w')
        # own session: bringup's Ctrl-C reaches a node only through bringup's ordered stop;
        # SIGTERM on bringup's death, so a kill -9 of bringup leaves no node behind
        self.popen = subprocess.Popen(cmd, env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                      stdin=subprocess.DEVNULL, start_new_session=True,
                                      preexec_fn=_terminate_with_parent(os.getpid()))

    @property
    def name(self) -> str:
        return self.spec.name

    def poll(self) -> int | None:
        return self.popen.poll()

    def signal(self, sig: int) -> None:
        if self.popen.poll() is None:
            try:
                os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                pass

    def done_code(self) -> int | None:
        """The exit code the node announced once its work was written (None: not yet,
        or never).  See rehab_node_base.exit_protocol."""
        self._log.flush()
        try:
            return read_done_code(self.stderr_path.read_text(errors='replace'))
        except OSError:
            return None

    def tail(self, lines: int = 8) -> str:
        self._log.flush()
        try:
            text = self.stderr_path.read_text(errors='replace').strip().splitlines()
        except OSError:
            return ''
        return '\n'.join(text[-lines:])

    def close(self) -> None:
        self._log.close()


def _report_stacks(hung: list[NodeProcess]) -> None:
    """A node that ignored SIGINT: have it write its threads' stacks (SIGUSR1, see
    rehab_node_base.exit_protocol.STACK_DUMP_SIGNAL) and show them, so the hang names
    its place."""
    for proc in hung:
        proc.signal(STACK_DUMP_SIGNAL)
    time.sleep(0.5)
    for proc in hung:
        print(f'bringup: node "{proc.name}" ignored SIGINT; the end of its log, with its '
              f'stacks:\n{proc.tail(40)}', file=sys.stderr)


class Supervisor:
    """Owns the node processes; guarantees they are all gone when it is done."""

    def __init__(self, env: dict[str, str], log_dir: Path):
        self.env = env
        self.log_dir = log_dir
        self.nodes: list[NodeProcess] = []
        # nodes that hung or were killed in rclpy's teardown after their work was
        # written: name -> the raw exit status (a warning, counted in the summary)
        self.teardown_hangs: dict[str, int] = {}
        # rehab_bringup.respawn.Respawner: restarts a managed node that died (None: off)
        self.respawner = None

    def start(self, spec: NodeSpec) -> NodeProcess:
        proc = NodeProcess(spec, self.env, self.log_dir)
        self.nodes.append(proc)
        return proc

    def by_name(self, name: str) -> NodeProcess:
        return next(p for p in self.nodes if p.name == name)

    def check(self) -> None:
        """Raise NodeDied for the first node that exited when it must not have (and
        that the respawner, if any, does not restart)."""
        for proc in list(self.nodes):
            code = proc.poll()
            if code is None:
                continue
            code = self._effective_code(proc, code)
            if code == 0 and proc.spec.may_exit:
                continue
            if self.respawner is not None and self.respawner.takes(proc, code):
                continue
            raise NodeDied(proc.name, code, proc.tail(3))

    def stop(self, order: list[str] | None = None, timeout_s: float = 10.0) -> dict[str, int]:
        """SIGINT each node (in ``order`` first), then escalate; return exit codes."""
        names = order or []
        ordered = [p for n in names for p in self.nodes if p.name == n]
        ordered += [p for p in self.nodes if p not in ordered]
        for proc in ordered:
            proc.signal(signal.SIGINT)
        deadline = time.monotonic() + timeout_s
        for sig, wait_until in ((signal.SIGTERM, deadline), (signal.SIGKILL, deadline + 3.0)):
            while time.monotonic() < wait_until and any(p.poll() is None for p in ordered):
                time.sleep(0.02)
            hung = [p for p in ordered if p.poll() is None]
            if sig == signal.SIGTERM and hung:
                _report_stacks(hung)
            for proc in hung:
                print(f'bringup: node "{proc.name}" did not stop; sending '
                      f'{signal.Signals(sig).name}', file=sys.stderr)
                proc.signal(sig)
        codes = {}
        for proc in ordered:
            try:
                raw = proc.popen.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                raw = -9
            codes[proc.name] = self._effective_code(proc, raw)
            proc.close()
        return codes

    def _effective_code(self, proc: NodeProcess, raw: int) -> int:
        """A node that announced its work written and then hung in teardown (its own
        watchdog's exit 1, or our SIGTERM/SIGKILL) ends with the code it announced."""
        announced = proc.done_code()
        if announced is None or raw == announced:
            return raw
        if proc.name in self.teardown_hangs:
            return announced
        self.teardown_hangs[proc.name] = raw
        print(f'bringup: warning: node "{proc.name}" hung in rclpy teardown after its '
              f'work was written (exit status {raw}); its exit code is {announced}, '
              f'nothing was lost (see {proc.stderr_path})', file=sys.stderr)
        return announced
