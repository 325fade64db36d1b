"""``bringup.py --record``: the recorder as one more supervised node, stopped last."""
from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

from rehab_bringup.nodes import managed_names, module_of, plant_start_parameters, realtime
from rehab_bringup.supervisor import NodeSpec, Supervisor
from rehab_recording.bag import BagError, bag_metadata, recording_report
from rehab_recording.bag_format import CUSTOM_RECORDER, default_bag_dir, tapped_topics

__all__ = ['BringupRecording']

NODE_NAME = 'recorder'


def _positive(text: str) -> float:
    import argparse
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a number, got {text!r}') from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f'expected a number > 0, got {text!r}')
    return value


class BringupRecording:
    """What ``bringup.py --record`` adds: one more supervised process, stopped last.

    The recorder runs under its own Supervisor, so bringup stops it only after the
    plant and the others have exited (it must get /rehab/run_info).  With
    ``--composed`` it joins the composed process as its last node instead (unless
    ``--record-separate``): a subscriber in another process costs the publishers of
    a one-process graph system time for every message, intra-process delivery a
    fraction of it.  There its end_run runs after the plant's, so it still gets
    /rehab/run_info.
    """

    def __init__(self, bag_dir: Path, params_file: Path, run_dir: Path, clock: str,
                 in_process: bool = False, compression: str = 'zstd',
                 max_duration_s: float = 0.0, max_size_mb: float = 0.0,
                 realtime_parameters: dict[str, str] | None = None):
        self.bag_dir = Path(bag_dir)
        self.realtime_parameters = dict(realtime_parameters or {})
        self.compression = compression
        self.max_duration_s, self.max_size_mb = max_duration_s, max_size_mb
        self.params_file = params_file
        self.run_dir = run_dir
        self.clock = clock
        self.in_process = in_process
        self.supervisor = None
        self.tap_dir: Path | None = None     # the wall clock's taps (expect_in)
        self.tap_topics: list[str] = []
        if self.bag_dir.exists():
            raise FileExistsError(f'{self.bag_dir} exists already; rosbag2 will not overwrite')

    @staticmethod
    def add_argument(parser) -> None:
        parser.add_argument('--record', nargs='?', const='', default=None, type=str,
                            metavar='DIR',
                            help='record every topic into a rosbag2 (MCAP) bag in DIR '
                                 '(default recordings/rosbag2_<date-time>)')
        parser.add_argument('--record-compression', choices=('zstd', 'none'), default='zstd',
                            help='MCAP chunk compression of the bag (default zstd)')
        parser.add_argument('--max-bag-duration', type=_positive, default=0.0, metavar='S',
                            help='with --record: split the bag into files of S seconds of '
                                 'receive time, as ros2 bag record does (default: one file)')
        parser.add_argument('--max-bag-size', type=_positive, default=0.0, metavar='MB',
                            help='with --record: split the bag into files of MB megabytes '
                                 '(10^6 bytes) (default: one file)')
        parser.add_argument('--record-separate', action='store_true',
                            help='with --composed: record from a separate process instead '
                                 'of inside the composed one (slower)')

    @classmethod
    def from_args(cls, args, params_file: Path, run_dir: Path) -> BringupRecording | None:
        if args.record is None:
            return None
        bag = Path(args.record) if args.record else default_bag_dir()
        in_process = bool(getattr(args, 'composed', False)) and not args.record_separate
        return cls(bag, params_file, run_dir, args.clock, in_process,
                   getattr(args, 'record_compression', 'zstd'),
                   getattr(args, 'max_bag_duration', 0.0), getattr(args, 'max_bag_size', 0.0),
                   realtime(args, NODE_NAME))

    def expect_in(self, specs, mode: str, clock: str) -> None:
        """Every writer's activation waits for the recorder's reader too; with
        --composed the recorder joins the composed process unless --record-separate.
        On the wall clock every node writes its per-tick topics to a tap in a fresh
        directory, which :meth:`stop` removes."""
        ours = managed_names(specs)
        names = [n for n in ours if n != 'plant']
        start = plant_start_parameters(mode, clock, [*names, NODE_NAME])
        self.tap_topics = tapped_topics(mode, clock, plant_is_ours='plant' in ours)
        if self.tap_topics:
            # /dev/shm: the rings are memory, never written back to a disk
            shm = '/dev/shm' if Path('/dev/shm').is_dir() else None
            self.tap_dir = Path(tempfile.mkdtemp(prefix='rehab_tap_', dir=shm))
            start['runtime.tap_dir'] = str(self.tap_dir)
        for spec in specs:
            spec.parameters.update(start)
            spec.parameters.pop('runtime.clock_period_ticks', None)   # /clock every tick
        for spec in specs:
            if self.in_process and 'runtime.modules' in spec.parameters:
                spec.parameters['runtime.modules'] += ',' + module_of(NODE_NAME)
                spec.parameters.update(self._recorder_parameters())
                spec.parameters['runtime.drain_on_signal'] = 'false'

    def _recorder_parameters(self) -> dict[str, str]:
        return {'runtime.clock': self.clock, 'runtime.log_dir': str(self.run_dir),
                'runtime.bag_dir': str(self.bag_dir.resolve()),
                'runtime.params_file': str(self.params_file),
                'runtime.bag_compression': self.compression,
                'runtime.max_bag_duration_s': f'{self.max_duration_s:g}',
                'runtime.max_bag_size_mb': f'{self.max_size_mb:g}',
                **({'runtime.tap_dir': str(self.tap_dir),
                    'runtime.tap_topics': ','.join(self.tap_topics)} if self.tap_dir else {})}

    def start(self, env: dict[str, str]) -> None:
        self.bag_dir.parent.mkdir(parents=True, exist_ok=True)
        if self.in_process:
            return
        self.supervisor = Supervisor(env, self.run_dir)
        self.supervisor.start(NodeSpec(NODE_NAME, module_of(NODE_NAME),
                                       [self.params_file],
                                       {**self._recorder_parameters(), 'use_sim_time': 'false',
                                        'runtime.autostart': 'false',
                                        **self.realtime_parameters}))

    def check(self) -> None:
        if self.supervisor is not None:
            self.supervisor.check()

    def stop(self) -> dict[str, int]:
        try:
            if self.supervisor is None:
                return {}
            return self.supervisor.stop(timeout_s=15.0)
        finally:
            if self.tap_dir is not None:
                shutil.rmtree(self.tap_dir, ignore_errors=True)

    def add_to_summary(self, summary: dict) -> None:
        try:
            summary['recording'] = recording_report(self.bag_dir)
        except Exception as err:   # a broken bag must not hide the run's summary
            summary['recording'] = {'error': f'{type(err).__name__}: {err}'}

    def report(self) -> None:
        state = 'bag' if (self.bag_dir / 'metadata.yaml').exists() else \
            'bag (not closed; repair with scripts/repair_bag.py)'
        failed = self._write_failed()
        if failed:
            state = f'bag (recording stopped early, readable up to there: {failed})'
        print(f'bringup: {state}: {self.bag_dir}', flush=True)

    def _write_failed(self) -> str | None:
        """Why the recorder stopped writing, from the bag's metadata (cheap: no
        message is read)."""
        try:
            custom = bag_metadata(self.bag_dir).get('custom_data') or {}
            return json.loads(custom.get(CUSTOM_RECORDER, '{}')).get('write_failed')
        except (BagError, ValueError, AttributeError):    # no metadata (killed): said above
            return None
