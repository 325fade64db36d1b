"""Tier 1: the raw fast path against rclpy.serialization, both ways (no graph).

Encode: our bytes deserialize to exactly the message we meant.  Decode: bytes that
rclpy serialized decode at the fast offsets to the same values as the full decoder;
every other buffer (other names, a frame_id, truncated, over-long, garbage) is left
to the full decoder, and where that fails it is a counted rejection, never a crash.
"""
from __future__ import annotations

import math
import random

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from rehab_msgs_py import topics
from rehab_msgs_py.errors import RehabError
from rehab_msgs_py.fastpath import CommandCodec, JointStateCodec

NAMES = ('joint1', 'joint2')
STAMPS = [0, 1_000_000, 123_456_789_012, 1_797_292_508_293_654_072]


def joint_state(stamp, q, v=None, e=None, names=NAMES, frame=''):
    msg = JointState()
    msg.header.stamp = topics.ns_to_stamp(stamp)
    msg.header.frame_id = frame
    msg.name = list(names)
    msg.position = [float(x) for x in q]
    if v is not None:
        msg.velocity = [float(x) for x in v]
    if e is not None:
        msg.effort = [float(x) for x in e]
    return msg


def command(torque, stamp):
    msg = Float64MultiArray()
    msg.data = [float(x) for x in torque]
    msg.layout.dim = [MultiArrayDimension(label=f'stamp_ns={stamp}', size=2, stride=2)]
    return msg


@pytest.mark.parametrize('stamp', STAMPS)
@pytest.mark.parametrize('velocity', [None, (0.25, -1e-300)])
def test_encoded_joint_state_deserializes_to_the_intended_message(stamp, velocity):
    codec = JointStateCodec(NAMES)
    raw = codec.encode(stamp, (0.1, -2.5e7), velocity)
    msg = deserialize_message(raw, JointState)
    assert topics.stamp_to_ns(msg.header.stamp) == stamp
    assert list(msg.name) == list(NAMES) and msg.header.frame_id == ''
    assert list(msg.position) == [0.1, -2.5e7]
    assert list(msg.velocity) == ([] if velocity is None else list(velocity))
    assert list(msg.effort) == []
    # as long as its data: rosbags' strict reader takes it (a recorded message)
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    back = store.deserialize_cdr(raw, 'sensor_msgs/msg/JointState')
    assert list(back.position) == [0.1, -2.5e7] and list(back.name) == list(NAMES)
    assert codec.decode(raw) == (stamp, (0.1, -2.5e7), velocity)   # and back, fast


@pytest.mark.parametrize('stamp', STAMPS)
@pytest.mark.parametrize('torque', [(0.0, 0.0), (1.5, -49.999), (-1e-12, 3e8)])
def test_encoded_command_deserializes_to_the_intended_message(stamp, torque):
    raw = CommandCodec().encode(torque, stamp)
    msg = deserialize_message(raw, Float64MultiArray)
    assert list(msg.data) == list(torque)
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == \
        [(f'stamp_ns={stamp}', 2, 2)]
    assert msg.layout.data_offset == 0
    assert len(raw) == len(serialize_message(command(torque, stamp)))
    from rosbags.typesys import Stores, get_typestore
    back = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(raw, 'std_msgs/msg/Float64MultiArray')
    assert list(back.data) == list(torque)


@pytest.mark.parametrize('velocity, effort', [(None, None), ((1.0, 2.0), None),
                                              ((math.nan, math.nan), None),
                                              (None, (0.5, 0.5)), ((1.0, 2.0), (3.0, 4.0))])
def test_rclpy_serialized_joint_states_decode_fast_to_the_full_decoders_values(velocity,
                                                                               effort):
    rng = random.Random(1)
    for _ in range(50):
        stamp = rng.randrange(0, 2**31 * 10**9)      # header.stamp.sec is an int32
        q = (rng.uniform(-3, 3), rng.uniform(-3, 3))
        msg = joint_state(stamp, q, velocity, effort)
        decoder = topics.RawDecoder(NAMES)
        got = decoder.joint_state(serialize_message(msg), '/joint_states')
        want = topics.decode_joint_state(msg, '/joint_states')
        assert decoder.fast == 1 and decoder.slow == 0
        assert got.stamp_ns == want.stamp_ns == stamp
        np.testing.assert_array_equal(got.position_rad, want.position_rad)
        if want.velocity_radps is None:
            assert got.velocity_radps is None
        else:
            np.testing.assert_array_equal(got.velocity_radps, want.velocity_radps)


def test_rclpy_serialized_commands_decode_fast_to_the_full_decoders_values():
    rng = random.Random(2)
    for _ in range(100):
        stamp = rng.randrange(0, 10**rng.randrange(1, 19))
        torque = (rng.uniform(-50, 50), rng.uniform(-50, 50))
        decoder = topics.RawDecoder(NAMES)
        got = decoder.command(serialize_message(command(torque, stamp)))
        want = topics.decode_command(command(torque, stamp))
        assert decoder.fast == 1
        assert got[1] == want[1] == stamp
        np.testing.assert_array_equal(got[0], want[0])


@pytest.mark.parametrize('msg', [
    joint_state(5, (1.0, 2.0), names=('joint2', 'joint1')),                 # other order
    joint_state(5, (1.0, 2.0, 3.0), names=('joint1', 'joint2', 'joint3')),  # more joints
    joint_state(5, (1.0, 2.0), names=('jointA', 'joint2')),                 # other names
    joint_state(5, (1.0, 2.0), names=()),                                   # no names
    joint_state(5, (1.0, 2.0), frame='base'),                               # a frame_id
], ids=['order', 'more', 'other', 'unnamed', 'frame'])
def test_other_layouts_fall_back_to_the_full_decoder(msg):
    raw = serialize_message(msg)
    assert JointStateCodec(NAMES).decode(raw) is None
    decoder = topics.RawDecoder(NAMES)
    try:
        want = topics.decode_joint_state(msg, '/joint_states')
    except RehabError:
        with pytest.raises(RehabError):
            decoder.joint_state(raw, '/joint_states')
    else:
        got = decoder.joint_state(raw, '/joint_states')
        np.testing.assert_array_equal(got.position_rad, want.position_rad)
    assert decoder.fast == 0 and decoder.slow == 1


def test_the_names_checked_come_from_the_parameter():
    names = ('shoulder', 'elbow')
    raw = serialize_message(joint_state(7, (1.0, 2.0), names=names))
    assert JointStateCodec(names).decode(raw) == (7, (1.0, 2.0), None)
    assert JointStateCodec(NAMES).decode(raw) is None


def _mutations(raw: bytes):
    rng = random.Random(3)
    yield 'empty', b''
    for n in (1, 4, 11, len(raw) // 2, len(raw) - 1):
        yield f'truncated to {n}', raw[:n]
    yield 'over-long by 8', raw + bytes(8)
    yield 'over-long by 1 kB', raw + bytes(1024)
    yield 'big-endian flag', b'\x00\x00' + raw[2:]
    for i in range(40):
        buf = bytearray(raw)
        for _ in range(rng.randrange(1, 4)):
            buf[rng.randrange(len(buf))] = rng.randrange(256)
        yield f'garbage {i}', bytes(buf)
    for i in range(10):
        yield f'random {i}', bytes(rng.randrange(256) for _ in range(len(raw)))


@pytest.mark.parametrize('kind', ['joint_state', 'command', 'unlabelled command'])
def test_damaged_buffers_are_decoded_as_the_oracle_says_or_rejected_never_crash(kind):
    if kind == 'joint_state':
        raw = serialize_message(joint_state(123_000_000, (0.5, -0.5), (1.0, 2.0)))
        msg_type, decode = JointState, lambda d, b: d.joint_state(b, '/joint_states')
    else:
        msg = (command((1.0, 2.0), 123_000_000) if kind == 'command'
               else Float64MultiArray(data=[1.0, 2.0]))
        raw = serialize_message(msg)
        msg_type, decode = Float64MultiArray, lambda d, b: d.command(b)
        kind = 'command'
    rejected = 0
    for name, buf in _mutations(raw):
        decoder = topics.RawDecoder(NAMES)
        try:
            oracle = deserialize_message(buf, msg_type)
        except Exception:
            oracle = None
        sized = topics.COMMAND_MIN_BYTES <= len(buf) <= topics.COMMAND_MAX_BYTES
        try:
            got = decode(decoder, buf)
        except RehabError:
            rejected += 1
            if kind == 'command' and not sized:
                continue             # refused by size before deserializing (by design)
            if oracle is not None:   # valid CDR but not a valid sample (NaN, names...)
                with pytest.raises(RehabError):
                    (topics.decode_joint_state(oracle, '/joint_states')
                     if kind == 'joint_state' else topics.decode_command(oracle))
            continue
        assert oracle is not None, f'{name}: accepted bytes rclpy cannot deserialize'
        want = (topics.decode_joint_state(oracle, '/joint_states') if kind == 'joint_state'
                else topics.decode_command(oracle))
        if kind == 'joint_state':
            assert got.stamp_ns == want.stamp_ns, name
            np.testing.assert_array_equal(got.position_rad, want.position_rad)
        else:
            assert got[1] == want[1], name
            np.testing.assert_array_equal(got[0], want[0])
    assert rejected > 0      # the damaged set does contain rejections


def test_truncated_and_over_long_buffers_never_take_the_fast_path():
    raw = serialize_message(joint_state(1, (0.0, 0.0)))
    codec = JointStateCodec(NAMES)
    assert codec.decode(raw) is not None
    for buf in (raw[:-1], raw + b'\x00' * 8, raw[:40]):
        assert codec.decode(buf) is None
    cmd = serialize_message(command((0.0, 0.0), 42))
    assert CommandCodec().decode(cmd) is not None
    assert CommandCodec().decode(cmd[:-1]) is None and CommandCodec().decode(cmd + b'\0') is None


@pytest.mark.parametrize('data', [[], [1.0] * 64, [1.0]], ids=['empty', '64 values', 'one'])
def test_commands_of_impossible_size_are_refused_before_deserialization(data):
    """The 2 kHz flood of issue 10 (empty, over-long): refused on the buffer's length,
    without rclpy's deserialization (decoder.slow stays 0), as a named ShapeError."""
    from rehab_msgs_py.errors import ShapeError
    raw = serialize_message(Float64MultiArray(data=data))
    decoder = topics.RawDecoder(NAMES)
    with pytest.raises(ShapeError, match='bytes: a command is 36..512 bytes'):
        decoder.command(raw)
    assert decoder.slow == 0 and decoder.fast == 0


@pytest.mark.parametrize('data_offset', [0, 7])
def test_an_unlabelled_command_is_decoded_on_the_fast_path_as_rclpy_would(data_offset):
    """What a plain ros2_control client sends (no layout, 36 bytes): decoded at fixed
    offsets, with no stamp; the same values as rclpy's deserialization."""
    msg = Float64MultiArray(data=[1.0, -2.5e7])
    msg.layout.data_offset = data_offset
    raw = serialize_message(msg)
    assert len(raw) == topics.COMMAND_MIN_BYTES == CommandCodec.UNLABELLED_SIZE
    decoder = topics.RawDecoder(NAMES)
    torque, stamp = decoder.command(raw)
    assert list(torque) == list(deserialize_message(raw, Float64MultiArray).data)
    assert stamp is None and (decoder.fast, decoder.slow) == (1, 0)


def test_a_nan_command_without_layout_is_refused_without_deserialization():
    """The third kind of the 2 kHz flood of issue 10: [nan, 0.0], no layout.  It took
    rclpy's deserialization (~120 us of the plant's executor each); now a named
    NonFiniteError from the fast path."""
    from rehab_msgs_py.errors import NonFiniteError
    decoder = topics.RawDecoder(NAMES)
    with pytest.raises(NonFiniteError, match=r'expected finite values, got \[nan, 0.0\]'):
        decoder.command(serialize_message(Float64MultiArray(data=[math.nan, 0.0])))
    assert (decoder.fast, decoder.slow) == (1, 0)


def test_a_nan_command_is_a_named_non_finite_error_on_the_fast_path():
    from rehab_msgs_py.errors import NonFiniteError
    decoder = topics.RawDecoder(NAMES)
    with pytest.raises(NonFiniteError, match=r'data: expected finite values, got \[nan, 0.0\]'):
        decoder.command(CommandCodec().encode((math.nan, 0.0), 5))
    assert decoder.fast == 1


def _strict(data: bytes, msgtype: str):
    """rosbags' CDR reader: it refuses a buffer longer or shorter than its data."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(data, msgtype)


def test_the_status_ground_truth_wrench_and_zero_command_bytes_are_the_messages_exactly():
    # every per-tick topic is published as bytes, and the recorder's tap copies them:
    # rclpy reads back the message topics.* builds, and rosbags (strict about length)
    # reads them too, which rclpy's own serialize_message fails for the status
    from geometry_msgs.msg import WrenchStamped

    from rehab_node_base.wire import Wire
    wire = Wire(('joint1', 'joint2'), 1_000_000)
    values = {name: 0.25 * k for k, name in enumerate(topics.STATUS_FIELDS)}
    cases = [
        (wire.status_out(values, 12_000_001), topics.status_msg(values, 12_000_001),
         JointState, 'sensor_msgs/msg/JointState'),
        (wire.truth_out(7, (0.1, -0.2), (0.3, 0.4), (5.0, -6.0)),
         topics.joint_state_msg(7, np.array([0.1, -0.2]), np.array([0.3, 0.4]),
                                ('joint1', 'joint2'), effort_nm=np.array([5.0, -6.0])),
         JointState, 'sensor_msgs/msg/JointState'),
        (wire.wrench_out(3_000_000_000, (1.5, -2.5)),
         topics.wrench_msg(3_000_000_000, (1.5, -2.5)),
         WrenchStamped, 'geometry_msgs/msg/WrenchStamped'),
        (wire.command_out((0.0, 0.0), None), topics.command_msg((0.0, 0.0)),
         Float64MultiArray, 'std_msgs/msg/Float64MultiArray'),
    ]
    for data, expected, cls, msgtype in cases:
        assert deserialize_message(data, cls) == expected, msgtype
        _strict(data, msgtype)
    with pytest.raises(Exception, match='size mismatch'):
        _strict(serialize_message(topics.status_msg(values, 1)), 'sensor_msgs/msg/JointState')
