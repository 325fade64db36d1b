"""A managed node driven through every lifecycle transition from another process.

The test calls the observer's ``~/change_state`` and ``~/get_state`` services itself,
as ``ros2 lifecycle set /observer <transition>`` would (ros2cli has no wheel here),
and after each transition checks the state and what the node does: unconfigured, it
has no output topic; inactive, it takes samples but publishes nothing; active, it
answers each sample; cleaned up, its output topic is gone; shut down, it writes its
log and its process exits 0.
"""
from __future__ import annotations

import json

import pytest
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from sensor_msgs.msg import JointState

from graphutil import RosTester, start_node, stop
from rehab_config.schema import load_config
from rehab_msgs_py import topics

pytestmark = pytest.mark.graph
NAMES = load_config().robot.joint_names
DT_NS = 1_000_000


class Lifecycle:
    """``ros2 lifecycle get/set`` for one node, from the tester's node."""

    def __init__(self, tester: RosTester, node: str):
        self.tester = tester
        self.change = tester.node.create_client(ChangeState, f'/{node}/change_state')
        self.get = tester.node.create_client(GetState, f'/{node}/get_state')
        assert tester.spin_until(lambda: self.change.service_is_ready()
                                 and self.get.service_is_ready(), 60.0), 'no services'

    def _call(self, client, request):
        future = client.call_async(request)
        assert self.tester.spin_until(future.done, 60.0), 'no answer'
        return future.result()

    def state(self) -> str:
        return self._call(self.get, GetState.Request()).current_state.label

    def set(self, transition: int) -> bool:
        request = ChangeState.Request(transition=Transition(id=transition))
        return self._call(self.change, request).success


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
