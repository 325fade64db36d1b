"""bringup's view of a running graph: the nodes' /diagnostics, for the progress line
and for knowing when a driver's first measurement arrived."""
from __future__ import annotations

import os
import time

from rehab_bringup.progress import TickProgress

__all__ = ['GraphMonitor']


class GraphMonitor:
    """Follows /diagnostics (1 Hz per node) to show sim time, RTF and error."""

    def __init__(self, env: dict[str, str]):
        os.environ.update({k: env[k] for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')})
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        self.rclpy = rclpy
        rclpy.init(args=['bringup_monitor'], signal_handler_options=rclpy.SignalHandlerOptions.NO)
        self.node = rclpy.create_node('bringup_monitor')
        self.values: dict[str, dict[str, str]] = {}
        self.ticks: TickProgress | None = None
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)

    def _on_diag(self, msg) -> None:
        for status in msg.status:
            self.values[status.name] = {kv.key: kv.value for kv in status.values}

    def spin_for(self, seconds: float) -> None:
        self.rclpy.spin_once(self.node, timeout_sec=seconds)

    def line(self, dt_s: float, total_ticks: int) -> str | None:
        """The progress line when the plant's tick moved on, '' when it has not, None
        before the first tick; its RTF counts from the first tick seen."""
        plant = self.values.get('rehab/plant')
        if not plant or 'tick' not in plant:
            return None
        if self.ticks is None:
            self.ticks = TickProgress(dt_s, total_ticks)
        err = self.values.get('rehab/controller', {}).get('z1_norm')
        error = float(err) if err not in (None, 'None') else None
        return self.ticks.line(int(plant['tick']), time.monotonic(), error) or ''

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.shutdown()
