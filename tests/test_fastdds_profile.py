"""The Fast DDS profile every node loads (config/fastdds.xml: a 100 ms writer heartbeat).

Why it exists (docs/reference/clocks.md, "DDS: a lost sample is repaired quickly"): a
reliable reader delivers in order, so one sample lost from a starved reader's
shared-memory port holds back every later one until the writer's next heartbeat, 3 s by
Fast DDS's default.
Tier 1: the node base points Fast DDS at the file unless the user chose one.  Tier 3:
Fast DDS parses it without an error (a broken copy shows that an error would be seen).
"""
from __future__ import annotations

import subprocess

from graphutil import PYTHON, ROOT, graph_env
from rehab_config.schema import FASTDDS_PROFILE_FILE
from rehab_node_base.process import use_fastdds_profile

CREATE_A_WRITER = ('import rclpy; from std_msgs.msg import String; rclpy.init(); '
                   'n = rclpy.create_node("profile_check"); '
                   'n.create_publisher(String, "/profile_check", 10); print("created")')


def test_the_node_base_uses_our_profile_unless_one_is_chosen():
    env = {}
    use_fastdds_profile(env)
    assert env == {'FASTRTPS_DEFAULT_PROFILES_FILE': str(FASTDDS_PROFILE_FILE),
                   'RMW_FASTRTPS_PUBLICATION_MODE': 'SYNCHRONOUS'}
    chosen = {'FASTRTPS_DEFAULT_PROFILES_FILE': '/etc/my_profile.xml',
              'RMW_FASTRTPS_PUBLICATION_MODE': 'ASYNCHRONOUS'}
    use_fastdds_profile(chosen)
    assert chosen == {'FASTRTPS_DEFAULT_PROFILES_FILE': '/etc/my_profile.xml',
                      'RMW_FASTRTPS_PUBLICATION_MODE': 'ASYNCHRONOUS'}
    assert FASTDDS_PROFILE_FILE == ROOT / 'config' / 'fastdds.xml'
    assert '<heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec>' in \
        FASTDDS_PROFILE_FILE.read_text()


def _create_writer_with(profile, domain_id: int) -> str:
    env = dict(graph_env(domain_id), FASTRTPS_DEFAULT_PROFILES_FILE=str(profile))
    out = subprocess.run([PYTHON, '-c', CREATE_A_WRITER], env=env, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return out.stdout + out.stderr


def test_fast_dds_parses_our_profile_without_an_error(tmp_path, domain_id):
    broken = tmp_path / 'broken.xml'
    broken.write_text(FASTDDS_PROFILE_FILE.read_text().replace('<sec>0</sec>', '<sec>x</sec>'))
    assert 'XMLPARSER' in _create_writer_with(broken, domain_id)    # errors are seen
    out = _create_writer_with(FASTDDS_PROFILE_FILE, domain_id)
    assert 'created' in out and 'XMLPARSER' not in out and 'Error' not in out, out


# A writer that keeps everything (so the transport loses nothing, also on a loaded
# machine) and a KEEP_ALL reader, the recorder's, that takes nothing until the writer
# has published 6000 samples.  What the reader then holds is its history's limit.
HOLD_WHILE_NOT_TAKING = '''
import sys, time, rclpy
from rclpy.duration import Duration
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
rclpy.init()
node = rclpy.create_node('history_check')
pub = node.create_publisher(Float64MultiArray, '/history_check', QoSProfile(
    depth=10000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE))
sub = node.create_subscription(Float64MultiArray, '/history_check', lambda m: None,
    QoSProfile(depth=1, history=HistoryPolicy.KEEP_ALL,
               reliability=ReliabilityPolicy.RELIABLE), raw=True)
deadline = time.monotonic() + 30.0
while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
    time.sleep(0.05)
msg = Float64MultiArray(data=[1.0, 2.0])
for i in range(6000):
    pub.publish(msg)
    if i % 100 == 99:
        time.sleep(0.005)
pub.wait_for_all_acked(Duration(seconds=float(sys.argv[1])))
held = 0
with sub.handle:
    while sub.handle.take_message(Float64MultiArray, True) is not None:
        held += 1
print('held', held)
'''


def _held_by_a_reader_that_took_nothing(domain_id: int, profile, wait_s: float) -> int:
    env = dict(graph_env(domain_id))
    env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
    if profile is not None:
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)
    out = subprocess.run([PYTHON, '-c', HOLD_WHILE_NOT_TAKING, str(wait_s)], env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return int(out.stdout.split('held')[-1])


def test_a_recorder_six_seconds_behind_at_1khz_still_holds_every_sample(domain_id):
    """Fast DDS caps a KEEP_ALL reader at 5000 samples; the recorder, starved on a
    loaded machine, had every later sample refused (issue 30).  Our profile holds 30000."""
    assert _held_by_a_reader_that_took_nothing(domain_id, FASTDDS_PROFILE_FILE, 30.0) == 6000
    assert _held_by_a_reader_that_took_nothing(domain_id, None, 2.0) <= 5000   # the default
