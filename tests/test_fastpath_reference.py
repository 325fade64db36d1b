"""Tier 1: the /reference horizon as raw CDR (rehab_msgs_py.fastpath.TrajectoryCdr)
against rclpy.serialization, both ways (no graph).

Parse: whatever a buffer parses to is what the full deserializer reads from it, for
any JointTrajectory (names, frame_id, sequence lengths, a point unlike the others),
and a horizon's points after the first are read as one array;
a truncated or garbage buffer parses to None or to the oracle's own reading, never a
crash.  Encode: our bytes deserialize to exactly the intended message.  Decode with
validation (RawDecoder.reference_horizon): the same horizon as the typed decoder, and
the same named error for a bad one.
"""
from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from rehab_msgs_py import topics
from rehab_msgs_py.errors import RehabError
from rehab_msgs_py.fastpath import TrajectoryCdr

NAMES = ('joint1', 'joint2')
DT_NS = 1_000_000


def as_tuple(msg: JointTrajectory):
    return (topics.stamp_to_ns(msg.header.stamp), msg.header.frame_id, list(msg.joint_names),
            [(p.time_from_start.sec, p.time_from_start.nanosec, tuple(p.positions),
              tuple(p.velocities), tuple(p.accelerations), tuple(p.effort))
             for p in msg.points])


def random_trajectory(rng, uniform: bool) -> JointTrajectory:
    msg = JointTrajectory()
    msg.header.stamp.sec = int(rng.integers(0, 2 ** 31))
    msg.header.stamp.nanosec = int(rng.integers(0, 10 ** 9))
    msg.header.frame_id = 'f' * int(rng.integers(0, 5))
    msg.joint_names = ['j' * int(rng.integers(1, 6)) for _ in range(int(rng.integers(0, 4)))]
    counts = [int(rng.integers(0, 4)) for _ in range(4)]
    points = []
    for j in range(int(rng.integers(0, 12))):
        if not uniform:
            counts = [int(rng.integers(0, 4)) for _ in range(4)]
        values = [list(rng.normal(size=n)) for n in counts]
        point = JointTrajectoryPoint(positions=values[0], velocities=values[1],
                                     accelerations=values[2], effort=values[3])
        point.time_from_start = Duration(sec=int(rng.integers(-3, 100)), nanosec=j * 1000)
        points.append(point)
    if uniform and len(points) > 2 and rng.random() < 0.3:      # one point unlike the rest
        points[len(points) // 2].positions = list(rng.normal(size=counts[0] + 1))
    msg.points = points
    return msg


def oracle(buf: bytes):
    try:
        return as_tuple(deserialize_message(buf, JointTrajectory))
    except Exception:  # noqa: BLE001 - rclpy raises several kinds on bad bytes
        return None


@pytest.mark.parametrize('uniform', [False, True])
def test_parse_reads_what_rclpy_serialized(uniform):
    rng = np.random.default_rng(1 + uniform)
    for _ in range(200):
        msg = random_trajectory(rng, uniform)
        assert TrajectoryCdr.parse(serialize_message(msg)) == as_tuple(msg)


def test_damaged_buffers_parse_to_none_or_to_the_oracles_reading():
    rng = np.random.default_rng(3)
    parsed = refused = 0
    for _ in range(60):
        buf = serialize_message(random_trajectory(rng, bool(rng.integers(0, 2))))
        damaged = [buf[:cut] for cut in range(0, len(buf), 3)]
        damaged.append(bytes(rng.integers(0, 256, len(buf), dtype=np.uint8)))
        for _ in range(10):
            b = bytearray(buf)
            b[int(rng.integers(4, len(b)))] = int(rng.integers(0, 256))
            damaged.append(bytes(b))
        for b in damaged:
            result = TrajectoryCdr.parse(b)
            if result is None:
                refused += 1
                continue
            parsed += 1
            expected = oracle(b)
            assert expected is not None, len(b)
            # NaN bytes compare unequal to themselves: compare the raw reading
            assert repr(result) == repr(expected)
    assert parsed and refused


def test_encoded_horizon_deserializes_to_the_intended_message():
    rng = np.random.default_rng(4)
    q, dq, ddq = (rng.normal(size=(100, 2)) for _ in range(3))
    origin = 1_797_292_508_293_654_072
    buf = topics.reference_horizon_cdr(origin, 250, DT_NS, q, dq, ddq, NAMES)
    expected = topics.reference_horizon_msg(origin, 250, 1e-3, q, dq, ddq, NAMES)
    assert deserialize_message(buf, JointTrajectory) == expected
    # rclpy's bytes: padding left uninitialised, the rmw's longer size estimate
    assert TrajectoryCdr.parse(buf) == TrajectoryCdr.parse(serialize_message(expected))


def test_a_horizon_is_read_as_one_array_after_its_first_point():
    # the controller decodes it in the thread that answers the samples: point by point it
    # was the tail of the sample-to-command latency (docs/benchmarks/graph.md)
    q = np.arange(200.0).reshape(100, 2)
    buf = topics.reference_horizon_cdr(0, 50, DT_NS, q, -q, 2 * q, NAMES)
    _stamp, _frame, _names, runs = TrajectoryCdr.parse_runs(buf)
    assert [len(run.sec) for run in runs] == [1, 99]
    np.testing.assert_array_equal(runs[1].sequences[0], q[1:])
    assert runs[1].sequences[3].shape == (99, 0)


def test_raw_horizon_decodes_to_the_typed_decoders_arrays():
    rng = np.random.default_rng(5)
    q, dq, ddq = (rng.normal(size=(100, 2)) for _ in range(3))
    msg = topics.reference_horizon_msg(7_000_000, 40, 1e-3, q, dq, ddq, ('x', *NAMES))
    # other joints around ours, in another order: picked by name, like the typed path
    for point in msg.points:
        point.positions = [9.0, *point.positions]
        point.velocities = [9.0, *point.velocities]
        point.accelerations = [9.0, *point.accelerations]
    msg.joint_names = ['x', 'joint2', 'joint1', 'joint3'][:3]
    raw = topics.RawDecoder(NAMES)
    got = raw.reference_horizon(serialize_message(msg), DT_NS)
    expected = topics.decode_reference_horizon(msg, DT_NS, names=NAMES)
    assert got.origin_ns == expected.origin_ns
    for a, b in zip(got[1:], expected[1:], strict=True):
        assert a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(a, b)
    assert (raw.fast, raw.slow) == (1, 0)


@pytest.mark.parametrize('damage', ['nan', 'off_grid', 'short', 'names', 'empty'])
def test_a_bad_horizon_gets_the_typed_decoders_named_error(damage):
    q = np.zeros((5, 2))
    msg = topics.reference_horizon_msg(0, 0, 1e-3, q, q, q, NAMES)
    if damage == 'nan':
        msg.points[2].velocities = [0.0, float('nan')]
    elif damage == 'off_grid':
        msg.points[3].time_from_start.nanosec += 1
    elif damage == 'short':
        msg.points[1].accelerations = [0.0]
    elif damage == 'names':
        msg.joint_names = ['joint1', 'elbow']
    else:
        msg.points = []
    with pytest.raises(RehabError) as typed:
        topics.decode_reference_horizon(msg, DT_NS, names=NAMES)
    raw = topics.RawDecoder(NAMES)
    with pytest.raises(type(typed.value)) as fast:
        raw.reference_horizon(serialize_message(msg), DT_NS)
    assert str(fast.value) == str(typed.value)
    assert raw.slow == 1


def test_garbage_on_the_reference_topic_is_a_named_error_never_a_crash():
    raw = topics.RawDecoder(NAMES)
    rng = np.random.default_rng(6)
    for n in (0, 3, 12, 200):
        with pytest.raises(RehabError):
            raw.reference_horizon(bytes(rng.integers(0, 256, n, dtype=np.uint8)), DT_NS)
