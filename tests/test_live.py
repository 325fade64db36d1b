"""`bringup.py --live`: a real Foxglove WebSocket client watches a running graph.

Tier 3: the lockstep graph and the live-view node run as processes over DDS in their
own ROS_DOMAIN_ID (discovery on localhost).  The client speaks the Foxglove WebSocket
protocol (the SDK's server names it subprotocol ``foxglove.sdk.v1``), reads the
channel advertisements, subscribes to /joint_states and decodes the CDR messages
with rosbags.  Tier 1: the schemas and the CDR stamp reader.
"""
from __future__ import annotations

import asyncio
import json
import math
import socket
import struct
import time
from pathlib import Path

import numpy as np
import pytest

from graphutil import start_script, stop, wait_for_text, wait_no_processes
from rehab_live.schemas import LIVE_TOPICS, cdr_stamp_ns, ros2msg_schema
from rehab_msgs_py import contract

websockets = pytest.importorskip('websockets', reason='make setup installs websockets')
rosbags_typesys = pytest.importorskip('rosbags.typesys')
TYPESTORE = rosbags_typesys.get_typestore(rosbags_typesys.Stores.ROS2_JAZZY)
SUBPROTOCOL = 'foxglove.sdk.v1'


def test_every_contract_topic_is_served_with_its_ros2msg_schema():
    assert {t.name for t in LIVE_TOPICS} == set(contract.MESSAGE_TYPES)
    schema = ros2msg_schema('sensor_msgs/msg/JointState').decode()
    assert schema.startswith('std_msgs/Header header\nstring[] name\nfloat64[] position\n')
    assert 'MSG: builtin_interfaces/Time' in schema
    per_tick = {t.name for t in LIVE_TOPICS if t.decimate}
    assert contract.JOINT_STATES in per_tick and contract.DIAGNOSTICS not in per_tick


def test_cdr_stamp_is_read_from_the_header():
    JointState = TYPESTORE.types['sensor_msgs/msg/JointState']
    Header = TYPESTORE.types['std_msgs/msg/Header']
    Time = TYPESTORE.types['builtin_interfaces/msg/Time']
    msg = JointState(header=Header(stamp=Time(sec=3, nanosec=250_000_000), frame_id=''),
                     name=['joint1'], position=np.array([0.1]), velocity=np.array([]),
                     effort=np.array([]))
    data = bytes(TYPESTORE.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))
    assert cdr_stamp_ns('sensor_msgs/msg/JointState', data) == 3_250_000_000
    assert cdr_stamp_ns('std_msgs/msg/Float64MultiArray', data) is None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def listening_addresses(port: int) -> set[str]:
    """Local IPv4 addresses with a TCP socket listening on ``port`` (/proc/net/tcp)."""
    found = set()
    for line in Path('/proc/net/tcp').read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        addr, p = local.split(':')
        if int(p, 16) == port and state == '0A':
            found.add(socket.inet_ntoa(struct.pack('<I', int(addr, 16))))
    return found


async def watch_joint_states(port: int, window_s: float, want: int, timeout_s: float):
    """Connect, check the advertisements, subscribe to /joint_states and decode what
    arrives over ``window_s`` of wall time (at least ``want`` messages)."""
    async with websockets.connect(f'ws://127.0.0.1:{port}', subprotocols=[SUBPROTOCOL],
                                  open_timeout=20) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        channels: dict[str, dict] = {}
        deadline = time.monotonic() + timeout_s
        while not set(contract.MESSAGE_TYPES) <= set(channels):   # and the 3D view's
            op = json.loads(await asyncio.wait_for(ws.recv(), deadline - time.monotonic()))
            if op['op'] == 'advertise':
                channels.update({c['topic']: c for c in op['channels']})
        for topic, msgtype in contract.MESSAGE_TYPES.items():
            ch = channels[topic]
            assert (ch['encoding'], ch['schemaName'], ch['schemaEncoding']) == \
                ('cdr', msgtype, 'ros2msg'), ch
        await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': 7, 'channelId': channels[contract.JOINT_STATES]['id']}]}))
        messages, t0 = [], time.monotonic()
        while len(messages) < want or time.monotonic() - t0 < window_s:
            frame = await asyncio.wait_for(ws.recv(), deadline - time.monotonic())
            if isinstance(frame, bytes) and frame[0] == 0x01:      # MessageData
                sub_id, log_time = struct.unpack_from('<IQ', frame, 1)
                assert sub_id == 7
                msg = TYPESTORE.deserialize_cdr(frame[13:], 'sensor_msgs/msg/JointState')
                messages.append((log_time, msg))
        return messages, time.monotonic() - t0


def test_live_view_serves_joint_states_to_a_foxglove_websocket_client(tmp_path, domain_id):
    port = free_port()
    run_dir = tmp_path / 'run'
    # 40 s of sim time: the viewer starts only once time runs, and a short lockstep run
    # (10 s at an RTF of 2-3) could end before it had its messages (seen in a CI run)
    proc = start_script('bringup.py', ['--duration', '40', '--settle', '1', '--quiet',
                                       '--live', port, '--domain-id', domain_id,
                                       '--run-dir', run_dir], domain_id)
    try:
        wait_for_text(run_dir / 'live.log', 'live view: Foxglove WebSocket on', timeout=90)
        assert listening_addresses(port) == {'127.0.0.1'}       # localhost unless asked
        messages, wall_s = asyncio.run(watch_joint_states(port, 3.0, want=5, timeout_s=90))
        out, err = proc.communicate(timeout=180)
    finally:
        stop(proc)
    assert proc.returncode == 0, out + err
    assert 'live view on ws://127.0.0.1:' in out
    stamps = [t for t, _ in messages]
    for log_time, msg in messages:
        assert list(msg.name) == list(contract.JOINT_NAMES)
        assert all(math.isfinite(x) and abs(x) < 1.0 for x in msg.position)
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        assert log_time == stamp                       # the timeline is the sample time
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    # decimated: at most one per 20 ms (50 Hz) of wall time, whatever the sim rate
    assert len(messages) <= 50 * wall_s * 1.2 + 3, (len(messages), wall_s)
    assert wait_no_processes(str(run_dir)) == []
