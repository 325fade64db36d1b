"""Split bags and a full disk (issue 30, items 3 and 4).

* ``--max-bag-duration`` / ``--max-bag-size``: several MCAP files in one bag whose
  metadata.yaml lists them all, read whole by analyze.py and by rosbags itself.
* A write that fails (a full disk): the recorder closes the bag where it is (readable,
  metadata written), names a ``recording_stopped`` safety event, and control runs to
  the end.  Unit tests inject ENOSPC into the writer's ``os.write``; the graph test
  records onto a tiny tmpfs (root only: skipped where mounting is not permitted).
"""
from __future__ import annotations

import errno
import json
import os
import subprocess
from pathlib import Path

import pytest
import yaml

from graphutil import assert_same_summary, run_script, wait_no_processes

TICKS = 1500
SHORT = ['--duration', '1.5', '--settle', '0.5', '--seed', '3']
PER_TICK = ('/clock', '/joint_states', '/plant/ground_truth', '/interaction_wrench',
            '/effort_controller/commands', '/controller/status')


def metadata(bag: Path) -> dict:
    return yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def rosbags_counts(bag: Path, decode: bool = True) -> dict[str, int]:
    """topic -> messages, every one read (and decoded) by rosbags' AnyReader (the unit
    tests' hand-made samples are not padded as rosbags' strict decoder wants)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    counts: dict[str, int] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _t, raw in reader.messages():
            if decode:
                reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    return counts


def mcap_count(path: Path) -> int:
    """Messages of one MCAP file, read alone by the mcap reader."""
    from mcap.reader import make_reader
    with path.open('rb') as stream:
        return sum(1 for _ in make_reader(stream).iter_messages())


def assert_files_listed(bag: Path) -> list[dict]:
    """Every file of metadata.yaml exists, reads alone, and the counts add up."""
    info = metadata(bag)
    files = info['files']
    assert [f['path'] for f in files] == info['relative_file_paths']
    assert sorted(p.name for p in bag.glob('*.mcap')) == sorted(info['relative_file_paths'])
    for f in files:
        assert mcap_count(bag / f['path']) == f['message_count'], f
    assert sum(f['message_count'] for f in files) == info['message_count']
    return files


# ------------------------------------------------------------- unit tests
class _Log:
    def __init__(self):
        self.lines: list[str] = []

    def warning(self, text, **_kw):
        self.lines.append(text)

    error = info = warning


def _sink(bag: Path, **kw):
    from rehab_msgs_py import topics
    from rehab_recording.sink import BagSink
    return BagSink(bag, {'clock': 'wall', 'mode': 'state_feedback'}, [topics.JOINT_STATES],
                   'wall', 1_000_000, kw.pop('compression', 'none'), '', _Log(), lambda: None,
                   **kw)


def _write(sink, batches: int, per_batch: int = 50, flush_every: int = 10) -> None:
    """Batches of /joint_states, received 1 ms apart, flushed as the taker does."""
    from rclpy.serialization import serialize_message

    from rehab_msgs_py import topics
    from rehab_recording.topic_table import TOPIC_TABLE
    index = next(i for i, t in enumerate(TOPIC_TABLE) if t.name == topics.JOINT_STATES)
    for b in range(batches):
        batch = []
        for j in range(per_batch):
            k = b * per_batch + j
            data = serialize_message(topics.joint_state_msg(k * 1_000_000, [0.1, 0.2]))
            batch.append((10**18 + k * 1_000_000, index, None, data))
        sink.write_batch(batch, None)
        if b % flush_every == flush_every - 1:
            sink.flush()


def test_split_by_size_and_duration_lists_every_file(tmp_path):
    for name, kw in (('by_size', {'max_bag_bytes': 150_000}),
                     ('by_duration', {'max_bag_duration_ns': 2_000_000_000})):
        bag = tmp_path / name
        sink = _sink(bag, **kw)
        _write(sink, 200)                         # 10 000 messages, 10 s of receive time
        stats = sink.close({})
        files = assert_files_listed(bag)
        assert len(files) >= 4, (name, files)
        assert stats['files'] == len(files)
        assert [f['path'] for f in files] == [f'{name}_{i}.mcap' for i in range(len(files))]
        assert rosbags_counts(bag, decode=False) == {'/joint_states': 10_000}
        if name == 'by_duration':   # each file spans at most the limit and one batch
            assert all(f['duration']['nanoseconds'] < 2.06e9 for f in files), files
            starts = [f['starting_time']['nanoseconds_since_epoch'] for f in files]
            assert starts == sorted(starts) and starts[0] == 10**18
        assert not (bag / '.rehab_reserve').exists()


def _disk_fills_after(monkeypatch, nbytes: int) -> dict:
    """os.write of the bag's files raises ENOSPC once ``nbytes`` are written; after
    that one failure the space comes back (what freeing the reserve does)."""
    import rehab_recording.bag_files as bag_files
    real = os.write
    state = {'left': nbytes, 'failures': 0}

    def write(fd, data):
        if state['left'] <= 0 and not state['failures']:
            state['failures'] += 1
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = len(data) if state['failures'] else min(len(data), state['left'])
        state['left'] -= n
        return real(fd, bytes(data[:n]))
    monkeypatch.setattr(bag_files.os, 'write', write)
    return state


@pytest.mark.parametrize('split', [0, 150_000])
def test_a_failed_write_closes_the_bag_readable_and_counts_the_rest(tmp_path, monkeypatch,
                                                                    split):
    state = _disk_fills_after(monkeypatch, 500_000)
    bag = tmp_path / 'bag'
    reasons: list[str] = []
    sink = _sink(bag, max_bag_bytes=split, on_write_failed=reasons.append)
    _write(sink, 200)
    stats = sink.close({})
    assert state['failures'] == 1
    assert len(reasons) == 1 and 'No space left on device' in reasons[0], reasons
    assert 'bag closed with' in reasons[0]
    in_bag = stats['messages']['/joint_states']
    assert 3_000 < in_bag < 10_000                      # what was on disk stays
    assert stats['not_written'] == 10_000 - in_bag      # the rest is counted
    assert stats['write_failed'] == reasons[0]
    assert rosbags_counts(bag, decode=False) == {'/joint_states': in_bag}
    files = assert_files_listed(bag)
    assert len(files) == 1 if not split else len(files) > 1
    recorder = json.loads(metadata(bag)['custom_data']['rehab.recorder'])
    assert recorder['write_failed'] == reasons[0] and recorder['not_written'] > 0


def test_bag_report_and_safety_name_a_stopped_recording():
    from rehab_safety.events import RECORDING_STOPPED, exit_code_for, safety_report
    recorder = {'safety_events': [{'t_s': 2.5, 'kind': RECORDING_STOPPED,
                                   'reason': 'bag writer failed: OSError: disk full'}]}
    report = safety_report({}, {}, {}, {'recorder': recorder})
    assert [(e['side'], e['kind']) for e in report['events']] == [('recorder',
                                                                   'recording_stopped')]
    assert report['verdict'] == 'safety event' and exit_code_for(report) == 3
    assert report['safe_stops'] == []                  # named, but no stop


# ------------------------------------------------------------- graph tests
graph = pytest.mark.graph


@graph
def test_split_bag_of_a_graph_run_is_read_whole(tmp_path, domain_id):
    bag, run_dir = tmp_path / 'bag', tmp_path / 'run'
    result = run_script('bringup.py', ['--mode', 'state_feedback', *SHORT, '--quiet',
                                       '--domain-id', domain_id, '--run-dir', run_dir,
                                       '--record', bag, '--max-bag-duration', '0.4',
                                       '--summary-json', tmp_path / 'live.json'], domain_id)
    assert result.returncode == 0, result.stdout + result.stderr
    assert wait_no_processes(str(run_dir)) == []
    files = assert_files_listed(bag)
    assert len(files) >= 3, files                  # 1.5 s of sim time, 0.4 s per file
    assert metadata(bag)['version'] == 9
    counts = rosbags_counts(bag)                   # rosbags reads the files as one bag
    assert all(counts[t] == TICKS for t in PER_TICK), counts
    live = json.loads((tmp_path / 'live.json').read_text())
    assert live['recording']['dropped'] == 0 and live['recording']['files'] == len(files)
    out = tmp_path / 'analysis'                    # analyze.py reads it whole
    result = run_script('analyze.py', [bag, '--out', out, '--no-figures'])
    assert result.returncode == 0, result.stdout + result.stderr
    assert_same_summary(live, json.loads((out / 'summary.json').read_text()),
                        skip=('timing',))


@pytest.fixture
def tiny_disk(tmp_path):
    """A 6 MB tmpfs (root: mount); skipped where mounting is not permitted."""
    where = tmp_path / 'disk'
    where.mkdir()
    mounted = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=6m', 'tmpfs', str(where)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here: {mounted.stderr.strip()}')
    try:
        yield where
    finally:
        subprocess.run(['umount', '-l', str(where)], check=False)


@graph
def test_full_disk_stops_the_recording_not_the_run(tmp_path, domain_id, tiny_disk):
    bag, run_dir, summary_path = tiny_disk / 'bag', tmp_path / 'run', tmp_path / 's.json'
    ticks = 8000        # uncompressed, ~1.3 MB per s of sim time: the disk fills at ~1.5 s
    result = run_script('bringup.py', ['--mode', 'state_feedback', '--duration', '8',
                                       '--settle', '0.5', '--quiet', '--domain-id', domain_id,
                                       '--run-dir', run_dir, '--record', bag,
                                       '--record-compression', 'none',
                                       '--summary-json', summary_path], domain_id, timeout=300)
    assert wait_no_processes(str(run_dir)) == []
    out = result.stdout + result.stderr
    # exit 3: a named safety event, not a failure of the run
    assert result.returncode == 3, out
    summary = json.loads(summary_path.read_text())
    events = [e for e in summary['safety']['events'] if e['kind'] == 'recording_stopped']
    assert len(events) == 1 and events[0]['side'] == 'recorder', summary['safety']
    assert 'No space left on device' in events[0]['reason']
    assert summary['safety']['safe_stops'] == [] and summary['safety']['estops'] == 0
    assert 'recorder: recording_stopped' in out
    assert 'bringup: bag (recording stopped early, readable up to there: ' in out
    # control ran to the end
    plant = json.loads((run_dir / 'plant.json').read_text())
    assert plant['ticks_completed'] == ticks and plant['completed']
    assert 'incomplete' not in summary and summary['timing']['ticks_without_command'] == 0
    # the bag up to the failure reads, with its metadata
    info = metadata(bag)
    assert json.loads(info['custom_data']['rehab.recorder'])['write_failed']
    counts = rosbags_counts(bag)
    assert 500 < counts['/joint_states'] < ticks, counts
    assert sum(counts.values()) == info['message_count']
    assert summary['recording']['write_failed'] and summary['recording']['closed_cleanly']
    assert not (bag / '.rehab_reserve').exists()


def test_repair_rebuilds_the_file_being_written_of_a_split_bag(tmp_path):
    """A recorder killed while splitting: its closed files stay, the one it was
    writing (no summary, no footer) is rebuilt, and metadata.yaml lists them all."""
    import shutil

    from rehab_recording.bag import repair_bag
    live = tmp_path / 'live'
    sink = _sink(live, max_bag_bytes=150_000)
    _write(sink, 150)                           # 7 500 messages, flushed every 10 batches
    killed = tmp_path / 'killed'
    shutil.copytree(live, killed / 'live')      # what a SIGKILL leaves on disk now
    sink.close({})
    bag = killed / 'live'
    assert not (bag / 'metadata.yaml').exists() and (bag / 'live.mcap').exists()
    closed = sorted(p.name for p in bag.glob('live_*.mcap'))
    assert len(closed) >= 3
    result = repair_bag(bag)
    files = assert_files_listed(bag)
    assert [f['path'] for f in files] == [*closed, f'live_{len(closed)}.mcap']
    assert 0 < result.messages == files[-1]['message_count']
    total = rosbags_counts(bag, decode=False)['/joint_states']
    assert 7_000 < total <= 7_500            # the last flush period may be lost
    assert (bag / 'live.mcap.damaged').exists() and not (bag / '.rehab_reserve').exists()
