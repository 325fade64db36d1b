"""The recorder's own /diagnostics status (``rehab/recorder/bag``): backlog, lag,
losses and the writer's health."""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from rehab_recording.sink import BagSink

__all__ = ['bag_status']


def bag_status(sink: BagSink, lag_warn_s: float, write_error: str | None,
               name: str) -> DiagnosticStatus:
    dropped = sink.dropped()
    level, message = DiagnosticStatus.OK, 'recording'
    if sink.lag_ms > lag_warn_s * 1e3:
        level, message = DiagnosticStatus.WARN, f'falling behind: {sink.lag_ms:.0f} ms'
    if dropped:
        level, message = DiagnosticStatus.WARN, f'{dropped} messages missing'
    if write_error:
        level, message = DiagnosticStatus.ERROR, f'writer failed: {write_error}'
    written = sink.written
    values = {'bag': str(sink.bag_dir), 'backlog': sink.backlog,
              'backlog_peak': sink.backlog_peak, 'lag_ms': f'{sink.lag_ms:.1f}',
              'lag_peak_ms': f'{sink.lag_peak_ms:.1f}', 'dropped': dropped,
              'messages_total': sum(written.values()), 'bytes_payload': sink.bytes_written}
    values.update({f'count{t}': n for t, n in written.items() if n})
    values.update({f'sequence_gaps{t}': n for t, n in sink.seq_gaps.items() if n})
    if sink.sim:
        values.update({f'tick_gaps{t}': n for t, n in sink.tick_gaps.items() if n})
    if sink.missing is not None:
        values.update({f'missing{t}': n for t, n in sink.missing.items()})
    return DiagnosticStatus(level=level, name=name, hardware_id='rehab', message=message,
                            values=[KeyValue(key=str(k), value=str(v))
                                    for k, v in values.items()])


def bag_array(status: DiagnosticStatus, stamp) -> DiagnosticArray:
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = stamp
    return msg
