"""bringup's view of a running graph: the nodes' /diagnostics, for the progress line
and for knowing when a driver's first measurement arrived."""
from __future__ import annotations

import os
import time

from rehab_bringup.progress import RateFromFirstTick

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
        self.rate: RateFromFirstTick | None = None
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)

    def _on_diag(self, msg) -> None:
        for status in msg.status:
            self.values[status.name] = {kv.key: kv.value for kv in status.values}

    def spin_for(self, seconds: float) -> None:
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
