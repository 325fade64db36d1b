"""What a rehab bag holds besides the messages, and what it should hold (no rclpy).

Shared by the recorder node, which writes it, and the bag reader, which checks it.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import yaml

from rehab_msgs_py import contract

__all__ = ['RUN_FILE', 'PARAMS_FILE', 'CUSTOM_RUN', 'CUSTOM_RECORDER', 'CUSTOM_PARAMS',
           'CUSTOM_REPAIRED', 'PLANT_TOPICS', 'PER_TICK_TOPICS', 'STREAMED_TOPICS',
           'per_tick_topics', 'tapped_topics',
           'default_bag_dir', 'run_settings', 'expected_samples', 'ROS_DISTRO',
           'set_ros_distro']

RUN_FILE = 'rehab_run.json'          # side files in the bag directory
PARAMS_FILE = 'params.yaml'
CUSTOM_RUN = 'rehab.run'             # keys of metadata.yaml custom_data
CUSTOM_RECORDER = 'rehab.recorder'
CUSTOM_PARAMS = 'rehab.params_yaml'
CUSTOM_REPAIRED = 'rehab.repaired'
ROS_DISTRO = 'jazzy'                 # the ROS 2 these bags are recorded from

# Published by the plant once per tick ...
PLANT_TOPICS = (contract.CLOCK, contract.JOINT_STATES, contract.GROUND_TRUTH, contract.WRENCH)
# ... and all topics that carry one message per tick in a complete run.
PER_TICK_TOPICS = (*PLANT_TOPICS, contract.OBSERVER_STATES, contract.COMMANDS,
                   contract.CONTROLLER_STATUS)
# Sent ahead of time, not per tick (the reference horizon: every tick's point is in
# some message); the recorder waits for their publishers too.
STREAMED_TOPICS = (contract.REFERENCE,)


def per_tick_topics(mode: str, clock: str) -> list[str]:
    """Topics that carry exactly one message per tick in a run of this mode and clock."""
    out = []
    for name in PER_TICK_TOPICS:
        if name == contract.CLOCK and clock != 'sim':
            continue
        if name == contract.OBSERVER_STATES and mode != 'output_feedback':
            continue
        out.append(name)
    return out


def tapped_topics(mode: str, clock: str, plant_is_ours: bool) -> list[str]:
    """The per-tick topics the recorder reads from our nodes' taps, not over DDS
    (rehab_node_base.tap): on the wall clock, every one our own nodes write.  In
    lockstep nothing is lost over DDS (the writers keep 3 s), so nothing is tapped."""
    if clock == 'sim':
        return []
    return [t for t in per_tick_topics(mode, clock) if plant_is_ours or t not in PLANT_TOPICS]


def default_bag_dir(root: Path | str = 'recordings') -> Path:
    """``recordings/rosbag2_<YYYY_MM_DD-HH_MM_SS>``, rosbag2's naming."""
    return Path(root) / time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S')


def run_settings(cfg, clock: str) -> dict[str, Any]:
    """What the bag analysis needs to compute the same summary as the live run."""
    return {**cfg.run.model_dump(), 'clock': clock, 'rate_hz': cfg.rate_hz,
            'dt_ns': int(round(cfg.dt_s * 1e9)), 'ticks': cfg.ticks,
            'uses_observer': cfg.run.mode == 'output_feedback'}


def expected_samples(run_info: dict) -> int:
    """Samples the plant published: every tick in lockstep; in wall time the ticks it
    had to skip (late wake-ups) are integrated but not published."""
    ticks = int(run_info.get('ticks_completed', 0))
    return int(run_info.get('samples_published', ticks))




def set_ros_distro(bag_dir: Path | str, distro: str = ROS_DISTRO, *,
                   files: list[dict] | None = None, custom: dict[str, str] | None = None
                   ) -> None:
    """Write ``ros_distro`` into metadata.yaml (rosbags' writer puts ``rosbags`` there);
    with ``files`` (a split bag: rehab_recording.bag_files), ``relative_file_paths``
    and ``files`` list them all; ``custom`` entries replace those of custom_data."""
    path = Path(bag_dir) / 'metadata.yaml'
    meta = yaml.safe_load(path.read_text())
    info = meta['rosbag2_bagfile_information']
    info['ros_distro'] = distro
    if files is not None:
        info['relative_file_paths'] = [f['path'] for f in files]
        info['files'] = files
    if custom:
        info['custom_data'] = {**(info.get('custom_data') or {}), **custom}
    tmp = path.with_suffix('.yaml.tmp')
    tmp.write_text(yaml.safe_dump(meta, sort_keys=False))
    tmp.replace(path)
