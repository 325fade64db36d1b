"""Tier 1: releasing an e-stop is deliberate (rehab_safety.estop)."""
from __future__ import annotations

from rehab_safety.estop import EstopLatch


def test_false_on_the_topic_never_releases():
    latch = EstopLatch(0.05)
    assert latch.engage()
    assert 'reset service' in latch.topic_false()
    assert latch.engaged and latch.refused_topic_resets == 1


def test_the_reset_service_releases_only_an_arm_at_rest():
    latch = EstopLatch(0.05)
    latch.engage()
    ok, why = latch.request_reset(0.4)
    assert not ok and 'not at rest' in why and latch.engaged
    ok, why = latch.request_reset(None)
    assert not ok and 'unknown' in why
    ok, why = latch.request_reset(0.01)
    assert ok and not latch.engaged and latch.resets == 1
    assert latch.request_reset(3.0) == (True, 'not engaged')
    assert latch.refused_resets == 2
