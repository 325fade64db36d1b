"""What the benchmarks that start a node graph share: its environment and CPU hogs."""
from __future__ import annotations

import os
import subprocess
import sys

__all__ = ['graph_env', 'start_hogs']


def graph_env(domain_id: int) -> dict[str, str]:
    """This environment, the graph in its own domain with discovery on this host, and
    bringup's own real-time default (on with the wall clock): what a user runs."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    env.pop('ROS_LOCALHOST_ONLY', None)
    env.pop('REHAB_REALTIME', None)
    return env


def start_hogs(n: int) -> list[subprocess.Popen]:
    """``n`` processes that spin at the normal priority (kill them when done)."""
    return [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(n)]
