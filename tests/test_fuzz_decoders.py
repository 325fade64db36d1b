"""Tier 1 fuzz: garbage CDR bytes and malformed labels through every decoder the nodes use.

For every subscribed data topic, random byte strings (and mutations of a valid
message: bit flips, truncations, extensions) go through what a node does with a
message: rclpy's CDR deserialization, then our decoder (rehab_msgs_py.topics).  Each
message must end in exactly one bucket: undecodable CDR (RehabNode deserializes
every subscription's bytes itself and counts these as MalformedMessageError; on the
graph: tests/test_garbage_cdr_graph.py), rejected with a named RehabError (the node
counts it), or accepted.  Anything else (OverflowError, IndexError, ...) would crash a node's
callback.  The seed is printed; set REHAB_FUZZ_SEED to replay one.
"""
from __future__ import annotations

import os
import random

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory

from rehab_msgs_py import topics
from rehab_msgs_py.errors import RehabError

SEED = int(os.environ.get('REHAB_FUZZ_SEED', random.SystemRandom().randrange(2 ** 32)))
PER_TOPIC = 400

DECODERS = {
    topics.JOINT_STATES: (JointState, lambda m: topics.decode_joint_state(
        m, topics.JOINT_STATES, need_velocity=True)),
    topics.OBSERVER_STATES: (JointState, lambda m: topics.decode_joint_state(
        m, topics.OBSERVER_STATES, need_velocity=True)),
    topics.REFERENCE: (JointTrajectory, lambda m: topics.decode_reference_horizon(m, 1_000_000)),
    topics.COMMANDS: (Float64MultiArray, topics.decode_command),
    topics.WRENCH: (WrenchStamped, topics.decode_wrench),
}
VALID = {
    topics.JOINT_STATES: topics.joint_state_msg(5_000_000, [0.1, 0.2], [0.0, 0.1]),
    topics.OBSERVER_STATES: topics.joint_state_msg(5_000_000, [0.1, 0.2], [0.0, 0.1]),
    topics.REFERENCE: topics.reference_horizon_msg(0, 5, 0.001, [[0.0, 0.14]] * 3,
                                                   [[0.07, 0.0]] * 3, [[0.0, -0.035]] * 3),
    topics.COMMANDS: topics.command_msg([1.0, 2.0], 5_000_000),
    topics.WRENCH: topics.wrench_msg(5_000_000, [1.0, 0.5]),
}
LABELS = ['stamp_ns=' + '9' * 400, 'stamp_ns=-1', 'stamp_ns=abc', 'stamp_ns=', 'stamp_ns=1e9',
          'stamp_ns=18446744073709551616', 'stamp_ns=\x00', 'stamp_ns=' + '1' * 5000]


def garbage(rng: random.Random, valid: bytes) -> bytes:
    kind = rng.randrange(4)
    if kind == 0:                                   # pure noise with a CDR header
        return b'\x00\x01\x00\x00' + rng.randbytes(rng.randrange(0, 96))
    if kind == 1:                                   # bit flips in a valid message
        data = bytearray(valid)
        for _ in range(rng.randrange(1, 6)):
            i = rng.randrange(len(data))
            data[i] ^= 1 << rng.randrange(8)
        return bytes(data)
    if kind == 2:                                   # truncated
        return valid[:rng.randrange(len(valid))]
    return valid + rng.randbytes(rng.randrange(1, 64))   # trailing junk


def classify(msg_type, decode, raw: bytes) -> str:
    try:
        msg = deserialize_message(raw, msg_type)
    except Exception:  # RehabNode counts these (MalformedMessageError)
        return 'undecodable'
    try:
        decode(msg)
    except RehabError:
        return 'rejected'
    return 'accepted'


@pytest.mark.parametrize('topic', sorted(DECODERS))
def test_garbage_cdr_never_escapes_the_decoders(topic):
    print(f'fuzz seed {SEED} (REHAB_FUZZ_SEED={SEED} replays it)')
    rng = random.Random(f'{SEED}:{topic}')
    msg_type, decode = DECODERS[topic]
    valid = serialize_message(VALID[topic])
    buckets = {'undecodable': 0, 'rejected': 0, 'accepted': 0}
    for _ in range(PER_TOPIC):
        buckets[classify(msg_type, decode, garbage(rng, valid))] += 1   # raises = a crash
    print(topic, buckets)
    assert sum(buckets.values()) == PER_TOPIC     # every message counted once
    assert buckets['rejected'] + buckets['undecodable'] > 0


@pytest.mark.parametrize('label', LABELS)
def test_every_malformed_stamp_label_is_a_named_rejection(label):
    msg = topics.command_msg([1.0, 2.0])
    msg.layout.dim = [MultiArrayDimension(label=label, size=2, stride=2)]
    raw = serialize_message(msg)                  # and it survives the wire
    with pytest.raises(RehabError, match='stamp_ns'):
        topics.decode_command(deserialize_message(raw, Float64MultiArray))


def test_out_of_range_header_stamps_decode_to_numbers_the_gate_can_refuse():
    msg = topics.joint_state_msg(0, [0.0, 0.0])
    msg.header.stamp.sec = -(2 ** 31)
    sample = topics.decode_joint_state(deserialize_message(serialize_message(msg), JointState),
                                       topics.JOINT_STATES)
    assert sample.stamp_ns < 0 and np.all(np.isfinite(sample.position_rad))
