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
