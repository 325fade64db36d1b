"""The arm in 3D in the live view: /robot_description and the link transforms on /tf.

Tier 1: the test's own protobuf reader of foxglove.FrameTransforms against the SDK's
encoder.  Tier 3: a Foxglove WebSocket client on a running lockstep graph receives the
URDF generated from the config (std_msgs/String, CDR) and the transforms, and the joint
angles in each transform message equal the /joint_states positions of the same stamp.
"""
from __future__ import annotations

import asyncio
import json
import struct
import time

import pytest

from graphutil import start_script, stop, wait_for_text, wait_no_processes
from rehab_config.schema import load_config
from rehab_msgs_py import contract
from rehab_mujoco.robot_description import joint_angle, urdf_from_config
from test_live import SUBPROTOCOL, TYPESTORE, free_port, websockets

FOXGLOVE_MESSAGES = pytest.importorskip('foxglove.messages')


def _fields(data: bytes) -> list[tuple[int, object]]:
    """(field number, value) of a protobuf message: varint, fixed64 (double), bytes."""
    out, i = [], 0
    while i < len(data):
        key, i = _varint(data, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(data, i)
        elif wire == 1:
            value, i = struct.unpack_from('<d', data, i)[0], i + 8
        elif wire == 2:
            size, i = _varint(data, i)
            value, i = data[i:i + size], i + size
        elif wire == 5:
            value, i = struct.unpack_from('<f', data, i)[0], i + 4
        else:
            raise ValueError(f'wire type {wire}')
        out.append((number, value))
    return out


def _varint(data: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = data[i]
        i += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            return value, i


def decode_frame_transforms(data: bytes) -> list[dict]:
    """foxglove.FrameTransforms: transforms = 1 (FrameTransform: timestamp = 1 {sec = 1,
    nsec = 2}, parent_frame_id = 2, child_frame_id = 3, translation = 4 {x, y, z},
    rotation = 5 {x, y, z, w}); proto3 leaves zeros out."""
    transforms = []
    for number, body in _fields(data):
        assert number == 1
        tf = {'stamp_ns': 0, 'parent': '', 'child': '', 'translation': [0.0] * 3,
              'rotation': [0.0] * 4}
        for n, value in _fields(body):
            if n == 1:
                stamp = dict(_fields(value))
                tf['stamp_ns'] = stamp.get(1, 0) * 1_000_000_000 + stamp.get(2, 0)
            elif n in (2, 3):
                tf['parent' if n == 2 else 'child'] = value.decode()
            elif n in (4, 5):
                key = 'translation' if n == 4 else 'rotation'
                for k, v in _fields(value):
                    tf[key][k - 1] = v
        transforms.append(tf)
    return transforms


def test_the_protobuf_reader_reads_what_the_sdk_writes():
    m = FOXGLOVE_MESSAGES
    msg = m.FrameTransforms(transforms=[m.FrameTransform(
        timestamp=m.Timestamp(sec=3, nsec=250), parent_frame_id='link1', child_frame_id='link2',
        translation=m.Vector3(x=0.35, y=0.0, z=-1.5),
        rotation=m.Quaternion(x=0.0, y=-0.2, z=0.0, w=0.98))])
    [tf] = decode_frame_transforms(msg.encode())
    assert tf == {'stamp_ns': 3_000_000_250, 'parent': 'link1', 'child': 'link2',
                  'translation': [0.35, 0.0, -1.5], 'rotation': [0.0, -0.2, 0.0, 0.98]}


async def watch_3d(port: int, want: int, timeout_s: float):
    async with websockets.connect(f'ws://127.0.0.1:{port}', subprotocols=[SUBPROTOCOL],
                                  open_timeout=20) as ws:
        channels: dict[str, dict] = {}
        deadline = time.monotonic() + timeout_s
        needed = {'/robot_description', '/tf', contract.JOINT_STATES}
        while not needed <= set(channels):
            op = json.loads(await asyncio.wait_for(ws.recv(), deadline - time.monotonic()))
            if op['op'] == 'advertise':
                channels.update({c['topic']: c for c in op['channels']})
        ids = {1: '/robot_description', 2: '/tf', 3: contract.JOINT_STATES}
        await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': i, 'channelId': channels[t]['id']} for i, t in ids.items()]}))
        got: dict[str, list] = {t: [] for t in ids.values()}
        while not got['/robot_description'] or len(got['/tf']) < want:
            frame = await asyncio.wait_for(ws.recv(), deadline - time.monotonic())
            if isinstance(frame, bytes) and frame[0] == 0x01:      # MessageData
                sub_id, log_time = struct.unpack_from('<IQ', frame, 1)
                got[ids[sub_id]].append((log_time, frame[13:]))
        return channels, got


@pytest.mark.graph
def test_a_viewer_gets_the_urdf_and_transforms_that_follow_the_joint_states(tmp_path,
                                                                             domain_id):
    port = free_port()
    run_dir = tmp_path / 'run'
    # 40 s of sim time: the viewer starts only once time runs, and a short lockstep run
    # (10 s at an RTF of 2-3) could end before it had its frames (seen in a CI run)
    proc = start_script('bringup.py', ['--duration', '40', '--settle', '1', '--quiet',
                                       '--live', port, '--domain-id', domain_id,
                                       '--run-dir', run_dir], domain_id)
    try:
        wait_for_text(run_dir / 'live.log', 'live view: Foxglove WebSocket on', timeout=90)
        channels, got = asyncio.run(watch_3d(port, want=10, timeout_s=90))
        out, err = proc.communicate(timeout=180)
    finally:
        stop(proc)
    assert proc.returncode == 0, out + err
    assert (channels['/robot_description']['encoding'],
            channels['/robot_description']['schemaName']) == ('cdr', 'std_msgs/msg/String')
    assert channels['/tf']['schemaName'] == 'foxglove.FrameTransforms'
    cfg = load_config()
    urdf = TYPESTORE.deserialize_cdr(got['/robot_description'][0][1], 'std_msgs/msg/String')
    assert urdf.data == urdf_from_config(cfg.robot, cfg.safety)
    positions = {}
    for _, data in got[contract.JOINT_STATES]:
        msg = TYPESTORE.deserialize_cdr(data, 'sensor_msgs/msg/JointState')
        positions[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = \
            list(msg.position)
    matched = 0
    for log_time, data in got['/tf']:
        transforms = decode_frame_transforms(data)
        assert [(t['parent'], t['child']) for t in transforms] == [
            ('base_link', 'link1'), ('link1', 'link2'), ('link2', 'end_effector')]
        assert {t['stamp_ns'] for t in transforms} == {log_time}
        if log_time in positions:     # the same sample, sent on both channels
            matched += 1
            angles = [joint_angle(t['rotation']) for t in transforms[:2]]
            assert angles == pytest.approx(positions[log_time], abs=1e-12)
    assert matched >= 5, (matched, len(got['/tf']))
    assert wait_no_processes(str(run_dir)) == []
