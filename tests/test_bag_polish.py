"""A recorded bag says jazzy, has zstd-compressed MCAP chunks that every reader here opens,
and the recorder's diagnostics carry sim time like every other node's.

Tier 3: one short lockstep run recorded over DDS (own ROS_DOMAIN_ID, localhost).
"""
from __future__ import annotations

import pytest
import yaml

from graphutil import new_domain_id, run_script, wait_no_processes
from rehab_msgs_py import contract


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('polish')
    domain_id = new_domain_id()
    result = run_script('bringup.py', ['--duration', '1.5', '--settle', '0.5', '--quiet',
                                       '--domain-id', domain_id, '--run-dir', tmp / 'run',
                                       '--record', tmp / 'bag'], domain_id, timeout=240)
    assert result.returncode == 0, result.stdout + result.stderr
    assert wait_no_processes(str(tmp / 'run')) == []
    return tmp / 'bag'


def test_metadata_names_the_ros_distro(bag):
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['ros_distro'] == 'jazzy'
    assert info['storage_identifier'] == 'mcap'
    # chunk compression lives in the storage, as rosbag2's mcap plugin does it
    assert info['compression_mode'] == '' and info['compression_format'] == ''


def test_mcap_chunks_are_zstd_and_readable_by_mcap_and_rosbags(bag):
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    path = next(bag.glob('*.mcap'))
    with path.open('rb') as f:
        reader = make_reader(f)
        chunks = reader.get_summary().chunk_indexes
        assert chunks and {c.compression for c in chunks} == {'zstd'}
        n = sum(1 for _ in reader.iter_messages(topics=[contract.JOINT_STATES]))
    assert n == 1500                       # one per tick of the 1.5 s run
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as r:
        conns = [c for c in r.connections if c.topic == contract.JOINT_STATES]
        msgs = [store.deserialize_cdr(raw, c.msgtype) for c, _, raw in r.messages(conns)]
    assert len(msgs) == 1500 and list(msgs[-1].name) == list(contract.JOINT_NAMES)


def test_recorder_diagnostics_carry_sim_time(bag):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    stamps: dict[str, list[int]] = {}
    with Reader(bag) as r:
        conns = [c for c in r.connections if c.topic == contract.DIAGNOSTICS]
        for c, _, raw in r.messages(conns):
            msg = store.deserialize_cdr(raw, c.msgtype)
            ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            for status in msg.status:
                stamps.setdefault(status.name, []).append(ns)
    assert 'rehab/recorder/bag' in stamps and 'rehab/recorder' in stamps
    for name in ('rehab/recorder', 'rehab/recorder/bag'):
        # sim time of a 1.5 s run, not the wall clock (~1.8e18 ns since 1970)
        assert max(stamps[name]) <= 2_000_000_000, (name, max(stamps[name]))
