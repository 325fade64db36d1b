"""Recorder node: every topic of the graph into a rosbag2 bag (version 9, MCAP storage).

What ``ros2 bag record`` would do, which has no PyPI wheel: rclpy raw subscriptions
deliver the serialized CDR bytes, and the pure-Python ``rosbags`` writer stores them
unchanged, so the bag reads like one from rosbag2.  What it records, when, and how
losses are counted: the package docstring (rehab_recording).

    python -m rehab_recording.recorder_node --ros-args --params-file config/rehab.yaml \
        --params-file config/scenarios.yaml -p runtime.bag_dir:=recordings/my_run
"""
from __future__ import annotations

import math
import signal
import sys
import time
from pathlib import Path
from typing import NoReturn

import rclpy
from diagnostic_msgs.msg import DiagnosticArray

from rehab_msgs_py import topics
from rehab_node_base.node import RehabNode
from rehab_node_base.process import run_node
from rehab_node_base.tap import TapSet
from rehab_recording.bag_diagnostics import bag_array, bag_status
from rehab_recording.bag_format import (
    STREAMED_TOPICS,
    default_bag_dir,
    per_tick_topics,
    run_settings,
)
from rehab_recording.sim_clock import SimClockFollower
from rehab_recording.sink import BagSink
from rehab_recording.taker import Drain, Taker, subscribe_all
from rehab_safety.events import RECORDING_STOPPED

__all__ = ['NODE_NAME', 'RecorderNode', 'main']

NODE_NAME = 'recorder'


class RecorderNode(RehabNode):
    """Threads: the executor (main) runs readiness, diagnostics and the drain check;
    the taker thread owns the subscriptions and the bag writer.  It records from
    configuration on (the latched topics first); cleanup closes the bag."""

    def __init__(self):
        super().__init__(NODE_NAME)

    def configure(self) -> None:
        super().configure()
        rt = self.rt
        self.sim = self.clock_mode == 'sim'
        self.finished = False
        self.per_tick = per_tick_topics(self.cfg.run.mode, self.clock_mode)
        self._must_match = [*self.per_tick, *STREAMED_TOPICS]
        self.sink = BagSink(Path(rt.bag_dir or default_bag_dir()),
                            run_settings(self.cfg, self.clock_mode), self.per_tick,
                            self.clock_mode, self.dt_ns, rt.bag_compression, rt.params_file,
                            self.get_logger(), self.publish_bag_diagnostics,
                            max_bag_bytes=int(rt.max_bag_size_mb * 1e6),
                            max_bag_duration_ns=int(rt.max_bag_duration_s * 1e9),
                            on_write_failed=self._write_failed)
        self.sim_clock = SimClockFollower(self, self.sink) if self.sim else None
        # subscriptions on a helper node the executor never sees: the taker waits on
        # them with its own wait set and takes in batches
        self.sub_node = rclpy.create_node(f'{NODE_NAME}_subscriptions', context=self.context,
                                          start_parameter_services=False)
        taps = TapSet.of(rt.tap_dir, rt.tap_topics)   # the wall clock: rehab_node_base.tap
        self.subs = subscribe_all(self.sub_node, self.clock_mode, skip=taps.topics)
        self.taker = Taker(self.sink, self.subs, self.context, self.get_logger(),
                           batch_period_s=rt.batch_period_s, flush_period_s=rt.flush_period_s,
                           lag_warn_s=rt.lag_warn_s, taps=taps)
        self._bag_diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_timer(1.0, self.publish_bag_diagnostics, clock=self.steady)
        self.create_timer(0.05, self._check_drained, clock=self.steady)
        self.taker.start()
        self.drain = Drain(rt.drain_idle_s, rt.drain_max_s, lambda: self.sink.last_message_perf)
        if rt.drain_on_signal:
            signal.signal(signal.SIGINT, self.drain.on_signal)
            signal.signal(signal.SIGTERM, self.drain.on_signal)
        self.get_logger().info(f'recording to {self.sink.bag_dir} ({self.clock_mode} time); '
                               f'per-tick topics {self.per_tick}')

    def activate(self) -> None:
        """Once every per-tick (and streamed) subscription is matched, and
        ``runtime.ready_grace_s`` later, so the publishers match it too (bringup
        activates the plant, which starts time, after us).  A topic without a
        publisher by ``runtime.ready_timeout_s`` (a hardware driver has no
        /plant/ground_truth) is named, and the rest recorded."""
        def unmatched() -> list[str]:   # a tapped topic's writers: in the graph
            return [t for t in self._must_match if (self.subs[t].get_publisher_count()
                    if t in self.subs else self.count_publishers(t)) < 1]

        def warn(left: list[str]) -> None:
            self.get_logger().warning(f'no publisher of {left} after '
                                      f'{self.rt.ready_timeout_s:g} s; recording the rest')
        self.readiness.when(unmatched, self._matched, on_timeout=warn)

    def _matched(self) -> None:
        time.sleep(self.rt.ready_grace_s)
        self.sink.snapshot_publishers(self.get_publishers_info_by_topic)

    def diagnostic_values(self) -> dict:
        return {'messages': sum(self.sink.written.values()), 'backlog': self.sink.backlog,
                'lag_ms': f'{self.sink.lag_ms:.1f}', 'dropped': self.sink.dropped()}

    def publish_bag_diagnostics(self) -> None:
        if self.sim_clock is not None:
            self.sim_clock.follow()
        status = bag_status(self.sink, self.rt.lag_warn_s,
                            self.taker.write_error or self.sink.write_failed,
                            f'rehab/{NODE_NAME}/bag')
        try:
            self._bag_diag_pub.publish(bag_array(status, self.get_clock().now().to_msg()))
        except Exception:   # context already shut down
            pass

    def _write_failed(self, reason: str) -> None:
        """The bag is closed: a safety event, not a stop (the arm is not in danger)."""
        self.run_log.record_event(RECORDING_STOPPED, reason)

    def event_time_s(self) -> float:
        """Sim time of the newest message; unknown with the wall clock."""
        return self.sink.sim_now_ns * 1e-9 if self.sim else math.nan

    def _check_drained(self) -> None:
        self.finished = self.finished or self.drain.done()

    def cleanup(self) -> None:
        self.end_run()
        super().cleanup()

    def write_results(self) -> None:
        self.taker.finish()      # takes and writes what is left
        taker = self.taker
        stats = self.sink.close(taker.stats())
        self.get_logger().info(
            f'bag closed: {self.sink.bag_dir} ({sum(self.sink.written.values())} messages, '
            f'{stats["dropped"]} dropped, backlog peak {self.sink.backlog_peak}, '
            f'lag peak {self.sink.lag_peak_ms:.1f} ms, cpu {stats["cpu_s"]:.2f} s)')
        self.write_log({}, stats)
        self.sub_node.destroy_node()
        if taker.write_error:
            raise RuntimeError(f'bag writer failed: {taker.write_error}')


def main(args=None) -> NoReturn:
    return run_node(NODE_NAME, RecorderNode, args)


if __name__ == '__main__':
    sys.exit(main())
