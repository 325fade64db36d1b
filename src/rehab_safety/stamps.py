"""Which sample stamps a node accepts: newer than the last, and near its own clock.

Without the window, one message stamped an hour ahead made every real sample after
it "not newer" and blinded the observer for good.  With it, a stamp is accepted only
if |stamp - now| <= window (now = the receiving node's clock: sim time with the sim
clock; with the wall clock, system time that does not step, rehab_node_base.wall_clock)
and it is newer than the last accepted one.  A step of the receiving host's system
clock therefore changes nothing; stamps that step themselves by more than the window
are refused, every one, until they agree with the clock again (docs/reference/clocks.md,
"A system clock that steps").
Every accepted stamp is therefore at most ``window`` ahead of the clock, so no single
message can lock the real stream out for longer than the window (docs/guides/safety.md,
"What triggers it").
The window must cover the clock offset between robot PC and control PC plus the
worst sample-to-receipt latency; default ``safety.stamp_window_s`` = 0.25 s.
"""
from __future__ import annotations

from rehab_msgs_py.errors import StampError

__all__ = ['StampGate']


class StampGate:
    """Per-topic stamp check; raises StampError (counted by the node) on a bad one.

    ``against_clock`` (wall clock): the window is around the node's clock (system
    time, always there).  Without it (lockstep, sim time): rclpy's own /clock
    subscription is best effort, so the node's sim clock may lag, stay at 0 or be
    system time (a node started without use_sim_time); the window is then around the
    last accepted stamp and the first sample anchors it.  That still refuses any
    jump of more than the window and can never stall the lockstep, since each
    accepted stamp moves the reference on.
    """

    def __init__(self, window_ns: int, topic: str, against_clock: bool = True):
        self.window_ns = int(window_ns)
        self.topic = topic
        self.against_clock = against_clock
        self.last_ns: int | None = None
        self.far_from_clock = 0
        self.not_newer = 0

    def check(self, stamp_ns: int, now_ns: int) -> None:
        """Accept ``stamp_ns`` (it becomes the last) or raise StampError."""
        last = self.last_ns
        if last is None and not self.against_clock:
            self.last_ns = stamp_ns                  # lockstep: the first sample anchors
            return
        reference = now_ns if self.against_clock else last
        offset = stamp_ns - reference
        if abs(offset) > self.window_ns:
            self.far_from_clock += 1
            what = 'our clock' if reference == now_ns else 'the last sample'
            raise StampError(f'{self.topic}: stamp {stamp_ns} ns is {offset * 1e-9:+.3f} s '
                             f'from {what} (window +-{self.window_ns * 1e-9:g} s)')
        # A last stamp far ahead of the clock means the clock went back (a restarted
        # simulation): forget it rather than refuse everything from now on.
        if (last is not None and stamp_ns <= last
                and (not self.against_clock or last - now_ns <= self.window_ns)):
            self.not_newer += 1
            raise StampError(f'{self.topic}: stamp {stamp_ns} ns is not newer than '
                             f'{last} ns (duplicate or out of order)')
        self.last_ns = stamp_ns
