"""A managed node driven through every lifecycle transition from another process.

The test calls the observer's ``~/change_state`` and ``~/get_state`` services, as
``ros2 lifecycle set /observer <transition>`` would (ros2cli has no wheel here),
and after each transition checks the state and what the node does: unconfigured, it
has no output topic; inactive, it takes samples but publishes nothing; active, it
answers each sample; cleaned up, its output topic is gone; shut down, it writes its
log and its process exits 0.
"""
from __future__ import annotations

import json

import pytest
from lifecycle_msgs.msg import Transition
from sensor_msgs.msg import JointState

from graphutil import RosTester, start_node, stop
from rehab_bringup.lifecycle import LifecycleError, LifecycleManager
from rehab_config.schema import load_config
from rehab_msgs_py import topics

pytestmark = pytest.mark.graph
NAMES = load_config().robot.joint_names
DT_NS = 1_000_000


class Lifecycle:
    """``ros2 lifecycle get/set`` for one node, over its services, through bringup's
    lifecycle manager (which also copes with a lost service response)."""

    GOAL = {Transition.TRANSITION_CONFIGURE: 'inactive', Transition.TRANSITION_ACTIVATE: 'active',
            Transition.TRANSITION_DEACTIVATE: 'inactive',
            Transition.TRANSITION_CLEANUP: 'unconfigured',
            Transition.TRANSITION_INACTIVE_SHUTDOWN: 'finalized'}

    def __init__(self, tester: RosTester, node: str):
        self.manager = LifecycleManager(tester.node, tester.spin_for)
        self.node = node

    def state(self) -> str:
        return self.manager.state(self.node, 60.0)

    def set(self, transition: int) -> bool:
        try:
            self.manager.change(self.node, transition, self.GOAL[transition])
        except LifecycleError:
            return False
        return True


def test_the_observer_goes_through_every_transition(tmp_path, domain_id):
    proc = start_node('rehab_observer.node', domain_id, {
        'runtime.autostart': 'false', 'runtime.log_dir': str(tmp_path)})
    tester = RosTester(domain_id)
    try:
        out = tester.collect(JointState, topics.OBSERVER_STATES, topics.data_qos('sim'))
        sensor = tester.publisher(JointState, topics.JOINT_STATES, topics.data_qos('sim'))
        life = Lifecycle(tester, 'observer')
        tick = [0]

        def answered(samples: int) -> int:
            """Publish ``samples`` consecutive ticks; how many estimates came back."""
            before = len(out)
            for _ in range(samples):
                sensor.publish(topics.joint_state_msg(tick[0] * DT_NS, [0.0, 0.14], None,
                                                      NAMES))
                tick[0] += 1
                tester.spin_for(0.01)
            tester.spin_for(1.0)
            return len(out) - before

        def output_topic() -> int:
            return tester.node.count_publishers(topics.OBSERVER_STATES)

        assert life.state() == 'unconfigured'
        assert output_topic() == 0
        assert not life.set(Transition.TRANSITION_ACTIVATE)    # not from unconfigured
        assert life.state() == 'unconfigured'

        assert life.set(Transition.TRANSITION_CONFIGURE)
        assert life.state() == 'inactive'
        assert tester.spin_until(lambda: output_topic() == 1, 10.0)
        assert tester.wait_for_subscribers(sensor)
        assert answered(20) == 0                                # inactive: silent

        assert life.set(Transition.TRANSITION_ACTIVATE)
        assert life.state() == 'active'
        assert answered(20) == 20                               # one estimate a sample
        assert [m.header.stamp.nanosec for m in out[-20:]] == [
            k * DT_NS for k in range(tick[0] - 20, tick[0])]

        assert life.set(Transition.TRANSITION_DEACTIVATE)
        assert life.state() == 'inactive'
        assert answered(20) == 0
        assert life.set(Transition.TRANSITION_ACTIVATE)         # and back
        assert answered(5) == 5
        assert life.set(Transition.TRANSITION_DEACTIVATE)

        assert life.set(Transition.TRANSITION_CLEANUP)
        assert life.state() == 'unconfigured'
        assert tester.spin_until(lambda: output_topic() == 0, 10.0)

        assert life.set(Transition.TRANSITION_CONFIGURE)        # configurable again
        assert life.state() == 'inactive'
        assert tester.spin_until(lambda: output_topic() == 1, 10.0)

        assert life.set(Transition.TRANSITION_INACTIVE_SHUTDOWN)
        assert proc.wait(timeout=30) == 0
        stats = json.loads((tmp_path / 'observer.json').read_text())
        assert stats['node'] == 'observer' and stats['updates'] == 0   # since reconfigured
    finally:
        tester.close()
        stop(proc, first=2)
