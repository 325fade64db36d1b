"""Recording: the recorder node, bringup --record, analyze.py and repair_bag.py.

The graph tests start the real graph as OS processes (scripts/bringup.py), each in
its own ROS domain (graphutil.new_domain_id) with discovery kept on localhost, for
1.5 s of sim time, and check that no process is left behind.  The unit tests at the
end need no graph.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml

import graphutil
from graphutil import (
    ROOT,
    assert_same_summary,
    run_script,
    start_bringup_until_running,
    stop,
    wait_for_bytes,
    wait_no_processes,
)

TICKS = 1500
SHORT = ['--duration', '1.5', '--settle', '0.5', '--seed', '3']
PER_TICK = {
    '/clock': 'rosgraph_msgs/msg/Clock',
    '/joint_states': 'sensor_msgs/msg/JointState',
    '/plant/ground_truth': 'sensor_msgs/msg/JointState',
    '/interaction_wrench': 'geometry_msgs/msg/WrenchStamped',
    '/observer/joint_states': 'sensor_msgs/msg/JointState',
    '/effort_controller/commands': 'std_msgs/msg/Float64MultiArray',
    '/controller/status': 'sensor_msgs/msg/JointState',
}
# The reference horizon: sent ahead of time; every tick's point is in some message.
STREAMED = {'/reference': 'trajectory_msgs/msg/JointTrajectory'}
OTHER = {'/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
         '/rehab/run_info': 'std_msgs/msg/String'}


# ------------------------------------------------------------------- helpers
def script(name: str, args: list, domain_id: int = 0, timeout: float = 120.0,
           cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return run_script(name, args, domain_id, timeout, cwd)


def assert_none_left(text: str, timeout: float = 15.0) -> None:
    left = wait_no_processes(text, timeout)
    for pid, _ in left:        # do not leave them to the next test either
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert left == [], left


def read_messages(bag: Path) -> dict[str, list]:
    """topic -> [(log time, message)] in file order, through rosbags' AnyReader."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    out: dict[str, list] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, reader.deserialize(raw, conn.msgtype)))
    return out


def stamp_ns(msg) -> int:
    stamp = msg.clock if hasattr(msg, 'clock') else msg.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def tick_of(topic: str, msg) -> int:
    if topic == '/effort_controller/commands':
        return int(msg.layout.dim[0].label.split('=')[1]) // 1_000_000
    if topic == '/controller/status':      # stamped with the sample; t_s agrees
        assert int(round(msg.position[0] / 1e-3)) == stamp_ns(msg) // 1_000_000
    return stamp_ns(msg) // 1_000_000


# ------------------------------------------------------------------ fixtures
@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """One recorded lockstep run, output feedback (every per-tick topic exists)."""
    tmp = tmp_path_factory.mktemp('recorded')
    bag, run_dir = tmp / 'bag', tmp / 'run'
    domain_id = graphutil.new_domain_id()
    result = script('bringup.py', ['--mode', 'output_feedback', *SHORT, '--quiet',
                                   '--domain-id', domain_id, '--run-dir', run_dir,
                                   '--record', bag, '--summary-json', tmp / 'live.json'],
                    domain_id)
    assert result.returncode == 0, result.stdout + result.stderr
    assert f'bringup: bag: {bag}' in result.stdout
    assert_none_left(str(run_dir))
    return {'bag': bag, 'run_dir': run_dir, 'live': json.loads((tmp / 'live.json').read_text()),
            'tmp': tmp}


# ---------------------------------------------------------------- the bag
graph = pytest.mark.graph


@graph
def test_metadata_is_rosbag2_version_9_with_mcap_storage(recorded):
    meta = yaml.safe_load((recorded['bag'] / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    files = info['relative_file_paths']
    assert len(files) == 1 and files[0].endswith('.mcap')
    assert (recorded['bag'] / files[0]).stat().st_size > 0
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert sum(t['message_count'] for t in topics.values()) == info['message_count']
    for name in {**PER_TICK, **STREAMED}:
        qos = topics[name]['topic_metadata']['offered_qos_profiles']
        assert qos and qos[0]['reliability'] == 'reliable', name
        assert topics[name]['topic_metadata']['type_description_hash'].startswith('RIHS01_')
    custom = info['custom_data']
    run = json.loads(custom['rehab.run'])
    assert (run['mode'], run['clock'], run['ticks']) == ('output_feedback', 'sim', TICKS)
    assert 'rehab.params_yaml' in custom and 'rehab.recorder' in custom


@graph
def test_every_topic_with_its_type_and_one_message_per_tick(recorded):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    with AnyReader([recorded['bag']],
                   default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
    assert {**PER_TICK, **STREAMED, **OTHER}.items() <= types.items()
    messages = read_messages(recorded['bag'])
    for topic in PER_TICK:
        ticks = [tick_of(topic, m) for _, m in messages[topic]]
        assert len(ticks) == TICKS, (topic, len(ticks))
        assert sorted(ticks) == list(range(TICKS)), topic       # each tick exactly once
    covered = {(p.time_from_start.sec * 10**9 + p.time_from_start.nanosec) // 10**6
               for _, m in messages['/reference'] for p in m.points}
    assert set(range(TICKS)) <= covered                         # every tick's reference
    assert len(messages['/reference']) < TICKS / 10             # off the per-tick path
    assert len(messages['/rehab/run_info']) == 1
    info = json.loads(messages['/rehab/run_info'][0][1].data)
    assert info['ticks_completed'] == TICKS


@graph
def test_receive_times_are_sim_time_and_never_decrease(recorded):
    from mcap.reader import make_reader
    bag = recorded['bag']
    mcap_file = next(bag.glob('*.mcap'))
    with mcap_file.open('rb') as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        times = [msg.log_time for _, _, msg in reader.iter_messages(log_time_order=False)]
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert summary.statistics.message_count == meta['message_count'] == len(times)
    assert all(b >= a for a, b in zip(times, times[1:], strict=False))
    # sim time: every tick's messages lie within [t_(k-1), t_k] of the recorded /clock
    assert times[-1] <= (TICKS - 1) * 1_000_000
    clock = read_messages(bag)['/clock']
    assert all(t == stamp_ns(m) for t, m in clock)


@graph
def test_mcap_reader_reads_every_message(recorded):
    from mcap.reader import make_reader
    mcap_file = next(recorded['bag'].glob('*.mcap'))
    counts: dict[str, int] = {}
    with mcap_file.open('rb') as stream:
        reader = make_reader(stream)
        for schema, channel, _msg in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
    assert all(counts[t] == TICKS for t in PER_TICK)


@graph
def test_live_summary_reports_a_complete_recording(recorded):
    rec = recorded['live']['recording']
    assert rec['storage'] == 'mcap' and rec['closed_cleanly'] and not rec['repaired']
    assert rec['dropped'] == 0
    assert rec['missing'] == dict.fromkeys(PER_TICK, 0)
    assert rec['bytes'] > 0


@graph
def test_analyze_gives_the_live_summary_figures_and_report(recorded):
    out = recorded['tmp'] / 'analysis'
    result = script('analyze.py', [recorded['bag'], '--out', out])
    assert result.returncode == 0, result.stdout + result.stderr
    summary = json.loads((out / 'summary.json').read_text())
    assert_same_summary(recorded['live'], summary, skip=('timing',))
    pngs = sorted(out.glob('*.png'))
    assert {p.stem for p in pngs} == {'tracking', 'velocity', 'torque', 'norms'}
    assert all(p.stat().st_size > 10_000 for p in pngs)
    html = (out / 'report.html').read_text()
    assert html.count('src="data:image/png;base64,') == len(pngs)
    assert 'rms_error [mrad]' in html and '/controller/status' in html
    import base64
    first = html.split('src="data:image/png;base64,')[1].split('"')[0]
    assert base64.b64decode(first)[:8] == b'\x89PNG\r\n\x1a\n'


def copy_bag_with_garbage(src: Path, dst: Path, garbage: dict[str, bytes]) -> None:
    """Copy a bag message by message, inserting one raw garbage message per topic
    after the first message of that topic (what a recorder stores when a publisher
    sends bytes that are not valid CDR of the type)."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    meta = yaml.safe_load((src / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    writer = Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP)
    for key, value in (meta.get('custom_data') or {}).items():
        writer.set_custom_data(key, value)
    writer.open()
    with Reader(src) as reader:
        conns = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=None,
                                             msgdef=c.msgdef.data, rihs01=c.digest)
                 for c in reader.connections}
        pending = dict(garbage)
        for conn, stamp, raw in reader.messages():
            out = conns[conn.id]
            writer.write(out, stamp, raw)
            if conn.topic in pending:
                writer.write(out, stamp, pending.pop(conn.topic))
    writer.close()


GARBAGE = {'/effort_controller/commands': b'\x00\x01\x00\x00\xff\xff\xff\x7f',
           '/plant/ground_truth': b'\x00\x01\x00\x00' + bytes(range(7)),
           '/reference': b'\x00\x01',
           '/controller/status': b'\x00\x01\x00\x00\x10\x00\x00\x00garbage'}


@graph
def test_analyze_skips_and_counts_recorded_garbage(recorded, tmp_path):
    bag = tmp_path / 'garbage_bag'
    copy_bag_with_garbage(recorded['bag'], bag, GARBAGE)
    out = tmp_path / 'analysis'
    result = script('analyze.py', [bag, '--out', out, '--no-figures'])
    assert result.returncode == 0, result.stdout + result.stderr
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['bag_analysis']['undecodable'] == {t: 1 for t in GARBAGE}
    assert 'undecodable' in result.stdout
    # the garbage is skipped: the rest of the bag gives the live run's numbers
    assert summary['rms_error_rad'] == pytest.approx(recorded['live']['rms_error_rad'],
                                                     rel=1e-9)


# ------------------------------------------------------------ interruptions
@graph
def test_bag_is_closed_and_readable_after_sigterm_of_bringup(tmp_path, domain_id):
    run_dir = tmp_path / 'run'
    # no DIR: the default recordings/rosbag2_<date-time>, relative to the working dir
    proc = start_bringup_until_running(run_dir, domain_id, ['--record'], cwd=tmp_path,
                                       merge_stderr=True)
    try:
        # zstd chunks: ~0.4 MB per s of sim time (1.26 MB uncompressed)
        wait_for_bytes(tmp_path / 'recordings', 1_000_000, proc)    # > 2 s of sim time on disk
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=60)
    finally:
        stop(proc, str(run_dir))
    assert proc.returncode == 143, out
    bags = list((tmp_path / 'recordings').glob('rosbag2_*'))
    assert len(bags) == 1, out
    bag = bags[0]
    assert f'bringup: bag: {bag.relative_to(tmp_path)}' in out or f'bag: {bag}' in out
    assert (bag / 'metadata.yaml').exists()
    messages = read_messages(bag)
    ticks = len(messages['/plant/ground_truth'])
    assert ticks > 100
    result = script('analyze.py', [bag, '--out', tmp_path / 'a', '--no-figures'])
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / 'a' / 'summary.json').read_text())
    assert summary['stable'] is False and 'incomplete' in summary
    # The recorder stops last and a signal leaves the plant's ROS context alive until
    # its log is written, so the bag has /rehab/run_info.  Its tick count is the ticks
    # completed; the last ground-truth sample may be that of a tick the signal ended.
    info = json.loads(messages['/rehab/run_info'][-1][1].data)
    assert not info['completed']
    assert info['ticks_completed'] in (ticks - 1, ticks)
    assert summary['ticks'] == info['ticks_completed']
    assert_none_left(str(run_dir))


@graph
def test_killed_recorder_is_recovered_by_repair_bag(tmp_path, domain_id):
    run_dir, bag = tmp_path / 'run', tmp_path / 'bag'
    proc = start_bringup_until_running(run_dir, domain_id, ['--record', bag],
                                       merge_stderr=True)
    try:
        wait_for_bytes(bag, 700_000, proc)                    # ~1.7 s of sim time
        graphutil.kill_9(str(bag), 'rehab_recording.recorder_node')
        out, _ = proc.communicate(timeout=60)
    finally:
        stop(proc, str(run_dir))
    assert proc.returncode != 0
    assert 'node "recorder" was killed by signal 9' in out
    assert not (bag / 'metadata.yaml').exists()
    assert_none_left(str(run_dir))

    result = script('repair_bag.py', [bag])
    assert result.returncode == 0, result.stdout + result.stderr
    assert (bag / 'metadata.yaml').exists()
    assert list(bag.glob('*.mcap.damaged'))
    messages = read_messages(bag)          # rosbags reads it ...
    ticks = sorted(tick_of('/plant/ground_truth', m) for _, m in messages['/plant/ground_truth'])
    assert len(ticks) > 200                # flushed every 0.5 s: most of 1.5 s survives
    assert ticks == list(range(len(ticks)))
    from mcap.reader import make_reader  # ... and so does the mcap reader
    with next(bag.glob('*.mcap')).open('rb') as stream:
        assert make_reader(stream).get_summary().statistics.message_count == \
            sum(len(v) for v in messages.values())
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert json.loads(meta['custom_data']['rehab.repaired'])['messages_recovered'] > 0
    result = script('analyze.py', [bag, '--out', tmp_path / 'a', '--no-figures'])
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / 'a' / 'summary.json').read_text())
    assert summary['recording']['repaired'] and summary['stable'] is False
    assert script('repair_bag.py', [bag]).returncode == 2     # nothing left to repair


# ------------------------------------------------------ other graph modes
@graph
def test_composed_graph_records_in_process_with_the_same_summary(tmp_path, domain_id):
    bag, run_dir = tmp_path / 'bag', tmp_path / 'run'
    result = script('bringup.py', ['--mode', 'model_based', *SHORT, '--quiet', '--composed',
                                   '--domain-id', domain_id, '--run-dir', run_dir, '--record', bag,
                                   '--summary-json', tmp_path / 'live.json'], domain_id)
    assert result.returncode == 0, result.stdout + result.stderr
    live = json.loads((tmp_path / 'live.json').read_text())
    assert live['recording']['dropped'] == 0
    counts = live['recording']['topics']
    assert all(counts[t] == TICKS for t in PER_TICK if t != '/observer/joint_states')
    assert '/observer/joint_states' not in counts          # no observer in model_based
    from rehab_recording.bag import read_bag, summary_from_bag
    assert_same_summary(live, summary_from_bag(read_bag(bag)), skip=('timing',))
    assert_none_left(str(run_dir))


@graph
def test_wall_clock_recording_counts_what_it_lost(tmp_path, domain_id):
    bag, run_dir = tmp_path / 'bag', tmp_path / 'run'
    result = script('bringup.py', ['--clock', 'wall', '--duration', '2', '--settle', '1',
                                   '--quiet', '--domain-id', domain_id, '--run-dir', run_dir,
                                   '--record', bag, '--summary-json', tmp_path / 's.json'],
                    domain_id)
    graphutil.assert_run_ok(result, tmp_path / 's.json', allow_stops=True)
    rec = json.loads((tmp_path / 's.json').read_text())['recording']
    assert isinstance(rec['dropped'], int) and rec['dropped'] >= 0
    assert set(rec['missing']) == {t for t in PER_TICK if t != '/clock'}
    # recount, independently of the report: what the plant says it published (its own
    # stats file) against the messages rosbags reads back from the bag
    published = json.loads((run_dir / 'plant.json').read_text())['samples_published']
    messages = read_messages(bag)
    assert published > 100        # of 2000 ticks: a loaded machine skips late samples
    assert rec['per_tick_expected'] == published
    for topic in ('/plant/ground_truth', '/joint_states'):
        assert rec['missing'][topic] == published - len(messages[topic]), topic
    stats = json.loads((run_dir / 'recorder.json').read_text())
    assert stats['clock'] == 'wall' and 'sequence_gaps' in stats
    # wall time: receive times are the system clock, inside the run
    times = [t for t, _ in messages['/plant/ground_truth']]
    assert abs(times[0] - time.time_ns()) < 600e9
    assert_none_left(str(run_dir))
    # a wall-clock bag can be analysed: the applied torque comes from the plant
    out = tmp_path / 'analysis'
    result = script('analyze.py', [bag, '--out', out, '--no-figures'])
    assert result.returncode == 0, result.stdout + result.stderr
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['clock'] == 'wall'
    assert summary['bag_analysis']['applied_torque_from'] == '/plant/ground_truth effort'
    assert all(abs(v) <= 50.0 for v in summary['torque_max_nm'])


@graph
def test_a_recorder_stopped_for_3_s_on_the_wall_clock_loses_nothing(tmp_path, domain_id):
    """The recorder's worst case, made to happen: SIGSTOP for 3 s in a wall-clock run.
    The per-tick topics wait in the writers' taps (rehab_node_base.tap) until it
    resumes; over DDS from keep-last-1 writers they were lost."""
    bag, run_dir, summary = tmp_path / 'bag', tmp_path / 'run', tmp_path / 's.json'
    proc = graphutil.start_script(
        'bringup.py', ['--clock', 'wall', '--duration', '10', '--settle', '1', '--quiet',
                       '--domain-id', domain_id, '--run-dir', run_dir, '--record', bag,
                       '--summary-json', summary], domain_id)
    try:
        graphutil.wait_for_text(run_dir / 'plant.log', 'time starts')
        time.sleep(2.0)
        recorder = [pid for pid, cmd in graphutil.processes_mentioning(str(run_dir))
                    if '-m rehab_recording.recorder_node ' in cmd]
        assert len(recorder) == 1, recorder
        os.kill(recorder[0], signal.SIGSTOP)
        time.sleep(3.0)
        os.kill(recorder[0], signal.SIGCONT)
        out, err = proc.communicate(timeout=120)
    finally:
        stop(proc, str(run_dir))
    graphutil.assert_run_ok(subprocess.CompletedProcess(proc.args, proc.returncode, out, err),
                            summary, allow_stops=True)
    rec = json.loads(summary.read_text())['recording']
    assert rec['lag_peak_ms'] > 2500, rec      # it did stop, and caught up after
    published = json.loads((run_dir / 'plant.json').read_text())['samples_published']
    messages = read_messages(bag)
    for topic in ('/joint_states', '/plant/ground_truth', '/interaction_wrench'):
        assert len(messages[topic]) == published, topic
    assert rec['dropped'] == 0, rec
    assert_none_left(str(run_dir))


# ------------------------------------------------------------- unit tests
def test_cdr_peeking_matches_rclpy_serialization():
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from rehab_msgs_py import topics
    from rehab_recording.cdr_peek import command_stamp_ns, header_stamp_ns, string_data
    data = serialize_message(topics.joint_state_msg(12_345_678_901, [0.1, 0.2]))
    assert header_stamp_ns(data) == 12_345_678_901
    data = serialize_message(topics.command_msg([1.0, 2.0], 987_654_321))
    assert command_stamp_ns(data) == 987_654_321
    assert command_stamp_ns(serialize_message(topics.command_msg([1.0, 2.0]))) is None
    assert string_data(serialize_message(String(data='{"a": 1}'))) == '{"a": 1}'


def test_fast_mcap_write_is_byte_identical_to_rosbags(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from rehab_recording.fast_mcap import fast_mcap_writer
    store = get_typestore(Stores.ROS2_JAZZY)
    files = []
    for name, fast in (('a', False), ('b', True)):
        writer = Writer(tmp_path / name, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        conns = [writer.add_connection(f'/t{i}', 'std_msgs/msg/String', typestore=store)
                 for i in range(3)]
        write = fast_mcap_writer(writer) if fast else writer.write
        assert write is not None
        for i in range(20_000):     # > 1 MiB: several chunks
            write(conns[i % 3], 1_000 + i, bytes([i % 251]) * (40 + i % 9))
        writer.close()
        files.append((tmp_path / name / f'{name}.mcap').read_bytes())
    a, b = files
    assert len(a) == len(b)
    diff = [i for i in range(len(a)) if a[i] != b[i]]
    assert len(diff) <= 2      # the bag's own name in the embedded metadata record


def test_repair_recovers_a_truncated_mcap_file(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from rehab_recording.bag import repair_bag, scan_mcap
    store = get_typestore(Stores.ROS2_JAZZY)
    bag = tmp_path / 'cut'
    writer = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conn = writer.add_connection('/x', 'std_msgs/msg/String', typestore=store)
    for i in range(40_000):
        writer.write(conn, i, b'\x00\x01\x00\x00' + bytes(60))
    writer.close()
    (bag / 'metadata.yaml').unlink()
    mcap_file = bag / 'cut.mcap'
    data = mcap_file.read_bytes()
    mcap_file.write_bytes(data[:len(data) * 2 // 3])     # killed mid-way: no footer
    scan = scan_mcap(mcap_file)
    assert not scan.complete and scan.error and 0 < len(scan.messages) < 40_000
    result = repair_bag(bag)
    assert result.messages == len(scan.messages)
    times = [t for _, t, _, _ in scan.messages]
    assert times == list(range(len(times)))              # a prefix, in order
    from rosbags.rosbag2 import Reader
    with Reader(bag) as reader:
        assert reader.message_count == result.messages
    with pytest.raises(Exception, match='needs no repair'):
        repair_bag(bag)


def test_bag_qos_conversion():
    from rehab_msgs_py import topics
    from rehab_recording.qos import bag_qos
    qos = bag_qos(topics.QOS_LATCHED)
    assert qos.reliability.name == 'RELIABLE' and qos.durability.name == 'TRANSIENT_LOCAL'
    assert qos.history.name == 'KEEP_LAST' and qos.depth == topics.QOS_LATCHED.depth
