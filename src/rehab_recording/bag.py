"""Reading, checking and repairing the rosbag2 bags of the recorder node.

* :func:`read_bag` opens a bag (rosbags ``AnyReader``, Jazzy typestore) and decodes
  the topics the analysis needs;
* :func:`trajectory_from_bag` rebuilds the run's :class:`Trajectory` from them, row
  for row the way bringup builds it from the node logs (``graph_log``):

  ========================  =====================================================
  Trajectory field          source in the bag
  ========================  =====================================================
  t_s, position, velocity   /plant/ground_truth (tick k from its stamp)
  force_n                   /interaction_wrench
  reference, its velocity   /reference (the one the controller paired by stamp)
  torque_nm                 /effort_controller/commands (tick from the
                            ``stamp_ns=`` label)
  saturated, weight_norm,   /controller/status (tick from its t_s field)
  nn_torque, z2, velocity
  estimate (velocity_used)
  ========================  =====================================================

  Run settings come from the bag's ``custom_data`` (``rehab.run``, written by the
  recorder) or its ``rehab_run.json`` side file; wall time and tick count from the
  plant's /rehab/run_info.
* :func:`summary_from_bag` is then the same summary as the live bringup run
  (``compute_summary`` with the same arguments, plus ``timing`` and ``recording``);
* :func:`recording_report` counts what the bag holds against what the plant
  published (the ``recording`` object of the summary);
* :func:`repair_bag` rebuilds a bag whose recorder was killed (no metadata.yaml, MCAP
  without summary or footer) from the records that are complete on disk.

Tick index of a stamp: in sim time t_k = k dt exactly; in wall time stamps are
``origin + k dt`` on the plant's schedule, and the origin is the earliest plant
stamp in the bag (tick 0 is always published first).
"""
from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from rehab_analysis.graph_log import assemble_trajectory, forward_fill
from rehab_analysis.summary import Trajectory, compute_summary, timing_summary
from rehab_config.schema import RunParams
from rehab_msgs_py import contract as topics
from rehab_recording.bag_files import RESERVE_NAME
from rehab_recording.bag_format import (
    CUSTOM_PARAMS,
    CUSTOM_RECORDER,
    CUSTOM_REPAIRED,
    CUSTOM_RUN,
    PLANT_TOPICS,
    RUN_FILE,
    expected_samples,
    per_tick_topics,
    set_ros_distro,
)
from rehab_safety.events import safety_report

__all__ = ['BagError', 'BagRun', 'read_bag', 'bag_metadata', 'trajectory_from_bag',
           'summary_from_bag', 'recording_report', 'scan_mcap', 'repair_bag',
           'RepairResult', 'storage_files']

DECODED = (topics.GROUND_TRUTH, topics.JOINT_STATES, topics.WRENCH, topics.REFERENCE,
           topics.COMMANDS, topics.CONTROLLER_STATUS, topics.RUN_INFO, topics.DIAGNOSTICS)


class BagError(RuntimeError):
    """The bag cannot be used; the message says why and what to do."""


def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


# ------------------------------------------------------------------ metadata
def bag_metadata(bag: Path) -> dict:
    """``rosbag2_bagfile_information`` of metadata.yaml."""
    path = Path(bag) / 'metadata.yaml'
    if not Path(bag).is_dir():
        raise BagError(f'{bag}: not a bag directory')
    if not path.exists():
        raise BagError(f'{bag}: no metadata.yaml (was the recorder killed?); '
                       f'run scripts/repair_bag.py {bag}')
    data = yaml.safe_load(path.read_text())
    try:
        return data['rosbag2_bagfile_information']
    except (KeyError, TypeError):
        raise BagError(f'{path}: not rosbag2 metadata') from None


def storage_files(bag: Path) -> list[Path]:
    bag = Path(bag)
    try:
        names = bag_metadata(bag)['relative_file_paths']
        return [bag / Path(n).name for n in names]
    except BagError:
        return sorted(bag.glob('*.mcap'))


def _custom(meta: dict, bag: Path) -> dict[str, Any]:
    """Run settings, recorder statistics and parameters kept with the bag."""
    custom = meta.get('custom_data') or {}
    out: dict[str, Any] = {'run': None, 'recorder': None, 'params_yaml': None,
                           'repaired': None}
    for key, name in ((CUSTOM_RUN, 'run'), (CUSTOM_RECORDER, 'recorder'),
                      (CUSTOM_REPAIRED, 'repaired')):
        if key in custom:
            out[name] = json.loads(custom[key])
    out['params_yaml'] = custom.get(CUSTOM_PARAMS)
    if out['run'] is None and (bag / RUN_FILE).exists():
        out['run'] = json.loads((bag / RUN_FILE).read_text())
    return out


# ------------------------------------------------------------------- reading
@dataclass
class BagRun:
    """What the analysis takes from one bag."""

    path: Path
    metadata: dict
    settings: dict                      # rehab.run: mode, scenario, gains, clock, ...
    recorder: dict | None               # rehab.recorder: the recorder's own statistics
    repaired: dict | None
    params_yaml: str | None
    topic_counts: dict[str, int]
    topic_types: dict[str, str]
    run_info: dict | None
    # decoded per topic, in file order: lists of tuples (see read_bag)
    ground_truth: list = field(default_factory=list)    # (stamp, q, dq)
    joint_states: list = field(default_factory=list)    # (stamp,)
    wrench: list = field(default_factory=list)          # (stamp, force)
    reference: list = field(default_factory=list)       # (stamp, t_s, q_d, dq_d)
    commands: list = field(default_factory=list)        # (stamp or None, torque)
    status: list = field(default_factory=list)          # (values (15,),)
    diagnostics: dict = field(default_factory=dict)     # status name -> {key: value}
    log_times: dict = field(default_factory=dict)       # topic -> np.ndarray of ns
    # messages recorded as they arrived but not decodable (garbage CDR, wrong shape):
    # skipped and counted per topic, never fatal
    undecodable: dict = field(default_factory=dict)     # topic -> count

    @property
    def dt_ns(self) -> int:
        return int(self.settings['dt_ns'])

    @property
    def dt_s(self) -> float:
        return 1.0 / float(self.settings['rate_hz'])


def read_bag(bag: Path | str) -> BagRun:
    """Open a bag with rosbags and decode what the analysis needs."""
    from rosbags.rosbag2 import Reader

    bag = Path(bag)
    meta = bag_metadata(bag)
    custom = _custom(meta, bag)
    if custom['run'] is None:
        raise BagError(f'{bag}: no run settings (custom_data {CUSTOM_RUN} or {RUN_FILE}); '
                       f'was it recorded by rehab_recording.recorder_node?')
    run = BagRun(path=bag, metadata=meta, settings=custom['run'], recorder=custom['recorder'],
                 repaired=custom['repaired'], params_yaml=custom['params_yaml'],
                 topic_counts={}, topic_types={}, run_info=None)
    times: dict[str, list[int]] = {}
    deserialize = _typestore().deserialize_cdr
    # rosbag2 Reader, not AnyReader: AnyReader takes a directory named *.bag for ROS 1
    with Reader(bag) as reader:
        for conn in reader.connections:
            run.topic_counts[conn.topic] = run.topic_counts.get(conn.topic, 0) + conn.msgcount
            run.topic_types[conn.topic] = conn.msgtype
        for conn, stamp, raw in reader.messages():
            times.setdefault(conn.topic, []).append(stamp)
            if conn.topic not in DECODED:
                continue
            try:
                _decode_into(run, conn.topic, deserialize(raw, conn.msgtype))
            except Exception:  # rosbags raises SerdeError, struct.error, IndexError ...
                run.undecodable[conn.topic] = run.undecodable.get(conn.topic, 0) + 1
    run.log_times = {t: np.asarray(v, dtype=np.int64) for t, v in times.items()}
    return run


def _stamp(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _vector2(values) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.shape != (2,):
        raise ValueError(f'expected 2 values, got {array.shape}')
    return array


def _decode_into(run: BagRun, topic: str, msg) -> None:
    """Append one decoded message; ValueError for one the analysis cannot use."""
    if topic == topics.GROUND_TRUTH:
        effort = np.asarray(msg.effort, dtype=float)
        run.ground_truth.append((_stamp(msg), _vector2(msg.position), _vector2(msg.velocity),
                                 effort if effort.shape == (2,) else None))
    elif topic == topics.JOINT_STATES:
        run.joint_states.append((_stamp(msg),))
    elif topic == topics.WRENCH:
        run.wrench.append((_stamp(msg), np.array([msg.wrench.force.x, msg.wrench.force.y])))
    elif topic == topics.REFERENCE:
        # A horizon: header.stamp = the stamp of tick 0, one point per tick ahead;
        # each point becomes one (stamp of its tick, t, q_d, dq_d) entry.
        origin = _stamp(msg)
        for p in msg.points:
            offset_ns = int(p.time_from_start.sec) * 1_000_000_000 + int(p.time_from_start.nanosec)
            run.reference.append((origin + offset_ns, offset_ns * 1e-9,
                                  _vector2(p.positions), _vector2(p.velocities)))
    elif topic == topics.COMMANDS:
        stamp = None
        if msg.layout.dim:
            try:
                stamp = topics.parse_stamp_label(msg.layout.dim[0].label)
            except ValueError:
                stamp = None
        run.commands.append((stamp, np.asarray(msg.data, dtype=float)))
    elif topic == topics.CONTROLLER_STATUS:
        if hasattr(msg, 'data'):           # bags before status became named signals
            run.status.append((np.asarray(msg.data, dtype=float),))
        else:
            named = dict(zip(msg.name, np.asarray(msg.position, dtype=float), strict=False))
            run.status.append((np.array([named.get(f, np.nan)
                                         for f in topics.STATUS_FIELDS]),))
    elif topic == topics.RUN_INFO:
        try:
            run.run_info = json.loads(msg.data)
        except ValueError:
            pass
    elif topic == topics.DIAGNOSTICS:
        for status in msg.status:
            run.diagnostics[status.name] = {kv.key: kv.value for kv in status.values}


# ------------------------------------------------------------- trajectory
def _origin_ns(run: BagRun) -> int:
    if run.settings.get('clock') == 'sim':
        return 0
    stamps = [s[0] for s in run.ground_truth] + [s[0] for s in run.joint_states] + \
        [s[0] for s in run.wrench]
    if not stamps:
        raise BagError(f'{run.path}: no plant sample in the bag')
    return min(stamps)


def _tick_count(run: BagRun, origin: int) -> int:
    if run.run_info and 'ticks_completed' in run.run_info:
        return int(run.run_info['ticks_completed'])
    if not run.ground_truth:
        return 0
    return max(topics.tick_from_ns(s[0], origin, run.dt_ns) for s in run.ground_truth) + 1


def trajectory_from_bag(run: BagRun) -> tuple[Trajectory, dict]:
    """The run's Trajectory, joined on the tick index as bringup joins the node logs.

    Returns (trajectory, info) with info: ticks, ticks_without_command (as bringup's
    timing), plant_rows_held (wall time: ticks whose sample the plant did not
    publish or the bag lacks; they hold the previous sample).
    """
    s = run.settings
    dt_ns, dt_s = run.dt_ns, run.dt_s
    origin = _origin_ns(run)
    n = _tick_count(run, origin)
    uses_observer = bool(s.get('uses_observer', s['mode'] == 'output_feedback'))

    def tick(stamp: int) -> int:
        return topics.tick_from_ns(stamp, origin, dt_ns)

    nan2 = lambda: np.full((n, 2), np.nan)   # noqa: E731
    plant = {'t_s': np.array([k * dt_s for k in range(n)], dtype=float),
             'position_rad': nan2(), 'velocity_radps': nan2(), 'force_n': nan2()}
    have = np.zeros(n, dtype=bool)
    for stamp, q, dq, _effort in run.ground_truth:
        k = tick(stamp)
        if 0 <= k < n:
            plant['position_rad'][k] = q
            plant['velocity_radps'][k] = dq
            have[k] = True
    have_force = np.zeros(n, dtype=bool)
    for stamp, force in run.wrench:
        k = tick(stamp)
        if 0 <= k < n:
            plant['force_n'][k] = force
            have_force[k] = True
    held = int(n - np.count_nonzero(have))
    if held:   # wall time: skipped samples; hold the last one (zero-order hold)
        for key in ('position_rad', 'velocity_radps'):
            plant[key] = forward_fill(plant[key], have)
        plant['force_n'] = forward_fill(plant['force_n'], have_force)

    ctrl = {'reference_rad': nan2(), 'reference_velocity_radps': nan2(),
            'velocity_used_radps': nan2(), 'torque_nm': nan2(),
            'saturated': np.zeros(n, dtype=bool), 'weight_norm': nan2(),
            'nn_torque_nm': nan2(), 'z2_radps': nan2(), 'computed': np.zeros(n, dtype=bool)}
    refs: dict[int, tuple] = {}
    for stamp, _t, q_d, dq_d in run.reference:
        refs[tick(stamp)] = (q_d, dq_d)
    ref_ticks = np.array(sorted(refs), dtype=np.int64)
    for stamp, torque in run.commands:
        if stamp is None or torque.shape != (2,):
            continue   # e-stop / watchdog zero commands answer no sample
        k = tick(stamp)
        if 0 <= k < n:
            ctrl['torque_nm'][k] = torque
    f = {name: i for i, name in enumerate(topics.STATUS_FIELDS)}
    for (values,) in run.status:
        if values.shape != (len(topics.STATUS_FIELDS),):
            continue
        k = int(round(values[f['t_s']] / dt_s))
        if not 0 <= k < n:
            continue
        ctrl['computed'][k] = True
        ctrl['saturated'][k] = bool(values[f['saturated']])
        ctrl['weight_norm'][k] = values[[f['weight_norm_1'], f['weight_norm_2']]]
        ctrl['nn_torque_nm'][k] = values[[f['nn_torque_1'], f['nn_torque_2']]]
        ctrl['z2_radps'][k] = values[[f['z2_1'], f['z2_2']]]
        ctrl['velocity_used_radps'][k] = values[[f['velocity_used_1'], f['velocity_used_2']]]
        ref = refs.get(k)
        if ref is None and len(ref_ticks):   # wall time: the newest reference not newer
            i = int(np.searchsorted(ref_ticks, k, side='right')) - 1
            ref = refs[int(ref_ticks[i])] if i >= 0 else None
        if ref is not None:
            ctrl['reference_rad'][k], ctrl['reference_velocity_radps'][k] = ref
    wall = s.get('clock') == 'wall'
    if wall:
        plant['applied_torque_nm'], source = _applied_torque(run, ctrl, n, tick)
    traj, missing = assemble_trajectory(plant, ctrl, n, uses_observer, hold_missing=wall)
    info_source = {'applied_torque_from': source} if wall else {}
    return traj, {'ticks': n, 'ticks_without_command': missing, 'plant_rows_held': held,
                  'uses_observer': uses_observer, **info_source}


def _applied_torque(run: BagRun, ctrl: dict, n: int, tick) -> tuple[np.ndarray, str]:
    """Wall clock: the torque that acted over each tick (n, 2) [N m], and its source.

    The simulated plant puts it into /plant/ground_truth ``effort`` (the torque that
    acted over the tick before the sample).  Bags without it (older ones, or a driver
    that has no ground truth) get the commanded torque held from tick to tick, which
    misses the driver's own watchdog and stops; the summary names the source.
    """
    torque = np.full((n, 2), np.nan)
    have = np.zeros(n, dtype=bool)
    for stamp, _q, _dq, effort in run.ground_truth:
        k = tick(stamp) - 1
        if effort is not None and 0 <= k < n:
            torque[k] = effort
            have[k] = True
    if np.any(have):
        return forward_fill(torque, have), '/plant/ground_truth effort'
    commanded = ctrl['torque_nm']
    have = np.all(np.isfinite(commanded), axis=1)
    if not np.any(have):
        return np.zeros((n, 2)), 'none (no command in the bag)'
    return forward_fill(commanded, have), '/effort_controller/commands (held)'


# ------------------------------------------------------------------ summary
def summary_from_bag(run: BagRun, traj: Trajectory | None = None,
                     info: dict | None = None) -> dict:
    """The live bringup summary, recomputed from the bag alone."""
    if traj is None or info is None:
        traj, info = trajectory_from_bag(run)
    s = run.settings
    run_info = run.run_info or {}
    if not np.any(traj.t_s >= 1.0 - 1e-9):
        raise BagError(f'{run.path}: {info["ticks"]} ticks recorded; a summary needs more '
                       f'than 1 s of run (its torque range starts at 1 s)')
    summary = compute_summary(
        traj, RunParams.model_validate({'network': 'paper',   # bags from before profiles
                                        **{k: s[k] for k in RunParams.model_fields if k in s}}),
        clock=s['clock'], wall_time_s=float(run_info.get('run_wall_s', 0.0)),
        uses_observer=info['uses_observer'])
    rejected = sum((run_info.get('rejected') or {}).values())
    for name, values in run.diagnostics.items():   # the other nodes' last report
        if name != 'rehab/plant' and 'rejected_total' in values:
            try:
                rejected += int(values['rejected_total'])
            except ValueError:
                pass
    summary['timing'] = timing_summary(
        run_info, messages_rejected=rejected,
        ticks_without_command=info['ticks_without_command'])
    if info['ticks'] < int(s['ticks']):
        summary['stable'] = False
        summary['incomplete'] = f"{info['ticks']} of {int(s['ticks'])} ticks"
    if not run.run_info:
        summary['stable'] = False
        summary['incomplete'] = (f"{info['ticks']} of {int(s['ticks'])} ticks; no "
                                 f"/rehab/run_info in the bag (recording cut short)")
    summary['recording'] = recording_report(run)
    # the plant's side of the safety report (its /rehab/run_info); the controller's
    # counters are in its node log, not in the bag
    summary['safety'] = safety_report(None, run_info, {'plant': run_info.get('rejected') or {}})
    # what only a reading of every message tells (not in the live summary)
    summary['bag_analysis'] = {
        'undecodable': dict(sorted(run.undecodable.items())),
        'applied_torque_from': info.get('applied_torque_from', '/effort_controller/commands')}
    return summary


# ---------------------------------------------------------------- recording
def _per_tick_topics(settings: dict) -> list[str]:
    return per_tick_topics(settings['mode'], settings['clock'])


def recording_report(bag: BagRun | Path | str) -> dict:
    """What the bag holds against what the plant published (the ``recording`` object).

    ``missing[topic]`` = samples the plant published (/rehab/run_info) minus messages
    of that per-tick topic in the bag; ``dropped`` counts only what the recorder lost:
    missing plant samples, commands the plant received but the bag lacks, and the
    recorder's queue overflow.  Identical whether computed by bringup right after the
    run or later by scripts/analyze.py, since both read only the bag.
    """
    if isinstance(bag, BagRun):
        path, meta, settings = bag.path, bag.metadata, bag.settings
        counts, run_info, recorder = bag.topic_counts, bag.run_info, bag.recorder
        repaired = bag.repaired
    else:
        path = Path(bag)
        meta = bag_metadata(path)
        custom = _custom(meta, path)
        settings, recorder, repaired = custom['run'], custom['recorder'], custom['repaired']
        counts = {}
        for entry in meta.get('topics_with_message_count') or []:
            name = entry['topic_metadata']['name']
            counts[name] = counts.get(name, 0) + int(entry['message_count'])
        run_info = _read_run_info(path)
    per_tick = _per_tick_topics(settings) if settings else []
    expected = expected_samples(run_info) if run_info else None
    missing = None if expected is None else {t: expected - counts.get(t, 0) for t in per_tick}
    dropped = None
    if missing is not None:
        dropped = sum(max(n, 0) for t, n in missing.items() if t in PLANT_TOPICS)
        if topics.COMMANDS in per_tick:
            dropped += max(0, int(run_info.get('commands_received', 0))
                           - counts.get(topics.COMMANDS, 0))
        # what the recorder saw as it happened (DDS sequence gaps, tick gaps)
        dropped = max(dropped, int((recorder or {}).get('dropped') or 0))
    files = storage_files(path)
    return {
        'storage': meta.get('storage_identifier'), 'version': meta.get('version'),
        'bytes': int(sum(f.stat().st_size for f in files if f.exists())),
        'messages': int(meta.get('message_count', sum(counts.values()))),
        'topics': dict(sorted(counts.items())),
        'per_tick_expected': expected,
        'missing': missing,
        'dropped': dropped,
        'backlog_peak': None if recorder is None else recorder.get('backlog_peak'),
        'lag_peak_ms': None if recorder is None else recorder.get('lag_peak_ms'),
        'closed_cleanly': recorder is not None,
        'repaired': repaired is not None,
        'files': len(meta.get('relative_file_paths') or []),
        # a write failed (a full disk): the bag ends there (rehab_recording.bag_files)
        'write_failed': None if recorder is None else recorder.get('write_failed'),
        'not_written': None if recorder is None else recorder.get('not_written'),
    }


def _read_run_info(bag: Path) -> dict | None:
    from rosbags.rosbag2 import Reader
    info = None
    deserialize = _typestore().deserialize_cdr
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == topics.RUN_INFO]
        if not conns:
            return None
        for conn, _t, raw in reader.messages(connections=conns):
            try:
                info = json.loads(deserialize(raw, conn.msgtype).data)
            except ValueError:
                pass
    return info


# -------------------------------------------------------------------- repair
def _closed_split_files(bag: Path, files: list[Path]) -> list[Path]:
    """The closed files of a split bag (``<bag>_<i>.mcap``, i = 0, 1, ...) when the rest
    is the one being written (``<bag>.mcap``, rehab_recording.bag_files); else []."""
    numbered = [bag / f'{bag.name}_{i}.mcap' for i in range(len(files) - 1)]
    if len(files) < 2 or sorted([*numbered, bag / f'{bag.name}.mcap']) != files:
        return []
    return numbered


def _add_closed_files(target: Path, closed: list[Path], last_name: str) -> None:
    """metadata.yaml of the rebuilt last file (in ``target``) extended by the closed
    files before it, each read from its own MCAP summary."""
    from mcap.reader import make_reader
    path = target / 'metadata.yaml'
    meta = yaml.safe_load(path.read_text())
    info = meta['rosbag2_bagfile_information']
    entries, by_topic = [], {}
    start, end = None, None
    for f in closed:
        with f.open('rb') as stream:
            summary = make_reader(stream).get_summary()
        if summary is None or summary.statistics is None:
            raise BagError(f'{f}: a closed file of the split bag has no summary')
        stats = summary.statistics
        for cid, n in stats.channel_message_counts.items():
            topic = summary.channels[cid].topic
            by_topic[topic] = by_topic.get(topic, 0) + n
        count = int(stats.message_count)
        first = int(stats.message_start_time) if count else 0
        entries.append({'path': f.name, 'starting_time': {'nanoseconds_since_epoch': first},
                        'duration': {'nanoseconds': int(stats.message_end_time) - first
                                     if count else 0}, 'message_count': count})
        if count:
            start = first if start is None else min(start, first)
            end = int(stats.message_end_time) if end is None else max(end, stats.message_end_time)
    last = dict(info['files'][0], path=last_name)
    if last['message_count']:
        first = last['starting_time']['nanoseconds_since_epoch']
        start = first if start is None else min(start, first)
        end = first + last['duration']['nanoseconds'] if end is None else max(
            end, first + last['duration']['nanoseconds'])
    for entry in info['topics_with_message_count']:
        entry['message_count'] += by_topic.pop(entry['topic_metadata']['name'], 0)
    if by_topic:
        raise BagError(f'{closed[0].parent}: topics {sorted(by_topic)} of the closed files '
                       f'are not in the file being written')
    info['files'] = [*entries, last]
    info['relative_file_paths'] = [e['path'] for e in info['files']]
    info['message_count'] = sum(e['message_count'] for e in info['files'])
    info['starting_time'] = {'nanoseconds_since_epoch': int(start or 0)}
    info['duration'] = {'nanoseconds': int((end or 0) - (start or 0))}
    path.write_text(yaml.safe_dump(meta, sort_keys=False))



@dataclass
class ScanResult:
    schemas: dict          # id -> mcap Schema
    channels: dict         # id -> mcap Channel
    messages: list         # (channel_id, log_time, publish_time, data) in file order
    complete: bool         # the file ended with a footer
    error: str | None      # why reading stopped early
    bytes_total: int
    bytes_read: int


def scan_mcap(path: Path) -> ScanResult:
    """Read every complete record of an MCAP file, stopping at the first broken one.

    A file whose writer was killed has no summary, no footer and possibly a
    truncated last record; the mcap StreamReader reads records (and the records
    inside complete chunks) in order, so everything before the damage is recovered.
    """
    from mcap.records import Channel, Footer, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas, channels, messages = {}, {}, []
    complete, error = False, None
    total = path.stat().st_size
    with path.open('rb') as stream:
        reader = StreamReader(stream, skip_magic=False, emit_chunks=False)
        try:
            for record in reader.records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    messages.append((record.channel_id, record.log_time, record.publish_time,
                                     bytes(record.data)))
                elif isinstance(record, Footer):
                    complete = True
        except Exception as err:   # truncated or damaged: keep what came before
            error = f'{type(err).__name__}: {err}' if str(err) else type(err).__name__
        read = stream.tell()
    return ScanResult(schemas, channels, messages, complete, error, total, read)


@dataclass
class RepairResult:
    bag: Path
    messages: int
    topics: dict[str, int]
    complete_before: bool
    error: str | None
    original: Path | None
    first_ns: int | None
    last_ns: int | None


def repair_bag(bag: Path | str, *, force: bool = False) -> RepairResult:
    """Rebuild metadata.yaml (and the MCAP summary) of a bag whose recorder died.

    The damaged file is kept beside the new one as ``<name>.mcap.damaged``.  Run
    settings and parameters are restored from the side files the recorder writes at
    start (``rehab_run.json``, ``params.yaml``) into ``custom_data``, and a
    ``rehab.repaired`` entry records what was recovered.  Of a split bag
    (rehab_recording.bag_files) the closed files ``<bag>_<i>.mcap`` stay as they are,
    the one being written (``<bag>.mcap``) is rebuilt as the next ``<bag>_<n>.mcap``,
    and metadata.yaml lists them all.  The disk reserve the recorder left is removed.
    """
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
    from rosbags.rosbag2.metadata import parse_qos

    bag = Path(bag)
    if bag.is_file() and bag.suffix == '.mcap':
        bag = bag.parent
    if not bag.is_dir():
        raise BagError(f'{bag}: not a bag directory')
    if (bag / 'metadata.yaml').exists() and not force:
        raise BagError(f'{bag}: metadata.yaml exists; the bag needs no repair '
                       f'(use --force to rebuild it anyway)')
    files = sorted(p for p in bag.glob('*.mcap'))
    closed = _closed_split_files(bag, files)
    if closed:          # a split bag: the files closed before stay, the last is rebuilt
        source, final_name = bag / f'{bag.name}.mcap', f'{bag.name}_{len(closed)}.mcap'
    elif len(files) == 1:
        source, final_name = files[0], files[0].name
    else:
        raise BagError(f'{bag}: expected one .mcap file, or the numbered files of a split '
                       f'bag and the one being written, found {[p.name for p in files]}')
    scan = scan_mcap(source)
    if not scan.channels:
        raise BagError(f'{source}: no complete channel record; nothing to recover '
                       f'({scan.error or "empty"})')

    typestore = _typestore()
    work = bag.parent / f'.{bag.name}.repair'
    if work.exists():
        shutil.rmtree(work)
    work.mkdir()
    target = work / source.stem            # rosbags names the file <dir>.mcap
    counts: dict[str, int] = {}
    try:
        writer = Writer(target, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)  # as recorded
        writer.open()
        conns = {}
        for cid, ch in sorted(scan.channels.items()):
            schema = scan.schemas.get(ch.schema_id)
            msgtype = schema.name if schema is not None else ''
            msgdef = schema.data.decode() if schema is not None else ''
            try:
                rihs01 = typestore.hash_rihs01(msgtype)
            except Exception:
                rihs01 = 'RIHS01_' + '0' * 64
            qos = parse_qos(ch.metadata.get('offered_qos_profiles', '')) if ch.metadata else []
            conns[cid] = writer.add_connection(ch.topic, msgtype, msgdef=msgdef, rihs01=rihs01,
                                               serialization_format=ch.message_encoding,
                                               offered_qos_profiles=qos)
            counts.setdefault(ch.topic, 0)
        first = last = None
        for cid, log_time, _pub, data in scan.messages:
            conn = conns.get(cid)
            if conn is None:
                continue
            writer.write(conn, log_time, data)
            counts[conn.topic] += 1
            first = log_time if first is None else min(first, log_time)
            last = log_time if last is None else max(last, log_time)
        if (bag / RUN_FILE).exists():
            writer.set_custom_data(CUSTOM_RUN, (bag / RUN_FILE).read_text().strip())
        if (bag / 'params.yaml').exists():
            writer.set_custom_data(CUSTOM_PARAMS, (bag / 'params.yaml').read_text())
        old = yaml.safe_load((bag / 'metadata.yaml').read_text()) \
            if (bag / 'metadata.yaml').exists() else None
        custom_old = ((old or {}).get('rosbag2_bagfile_information') or {}).get(
            'custom_data') or {}
        if CUSTOM_RECORDER in custom_old:          # --force on an intact bag keeps it
            writer.set_custom_data(CUSTOM_RECORDER, custom_old[CUSTOM_RECORDER])
        writer.set_custom_data(CUSTOM_REPAIRED, json.dumps({
            'source': source.name, 'messages_recovered': sum(counts.values()),
            'file_was_complete': scan.complete, 'stopped_at': scan.error,
            'bytes_read': scan.bytes_read, 'bytes_total': scan.bytes_total}, sort_keys=True))
        writer.close()
        set_ros_distro(target)
        if closed:
            _add_closed_files(target, closed, final_name)
        damaged = source.with_name(source.name + '.damaged')
        if damaged.exists():
            damaged.unlink()
        source.rename(damaged)
        (target / source.name).rename(bag / final_name)
        (target / 'metadata.yaml').replace(bag / 'metadata.yaml')
        (bag / RESERVE_NAME).unlink(missing_ok=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return RepairResult(bag, sum(counts.values()), counts, scan.complete, scan.error,
                        damaged, first, last)
