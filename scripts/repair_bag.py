#!/usr/bin/env python3
"""Recover a bag whose recorder was killed: rebuild its MCAP summary and metadata.yaml.

    .venv/bin/python scripts/repair_bag.py recordings/rosbag2_2026_01_01-12_00_00

A recorder stopped by SIGINT/SIGTERM closes its bag itself.  One killed with
SIGKILL (or by a crash or power loss) leaves ``<bag>/<bag>.mcap`` without its
summary and footer, and no metadata.yaml, so neither rosbags nor ``ros2 bag`` can
open it.  The recorder closes an MCAP chunk and flushes every 0.5 s, so the file
holds everything up to the last complete chunk.  This script reads every complete
record (mcap StreamReader, stopping at the first truncated one), writes a complete
MCAP file with the same topics, types, QoS and receive times, and metadata.yaml
with the run settings taken from the side files (rehab_run.json, params.yaml).  The
damaged file is kept as ``<name>.mcap.damaged``.  Of a split bag
(``--max-bag-duration`` / ``--max-bag-size``) the closed files ``<bag>_<i>.mcap`` are
kept as they are and the one being written, ``<bag>.mcap``, becomes the next
``<bag>_<n>.mcap``; metadata.yaml lists them all.  Then:

    .venv/bin/python scripts/analyze.py recordings/rosbag2_2026_01_01-12_00_00

(``ros2 bag reindex`` does the metadata part for bags with an intact MCAP file, but
it is not available from PyPI, and it cannot fix a file without a footer.)
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import sys
from pathlib import Path

from rehab_recording.bag import BagError, repair_bag


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also read by the docs' CLI reference)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('bag', type=Path, help='bag directory (or its .mcap file)')
    parser.add_argument('--force', action='store_true',
                        help='rebuild even if metadata.yaml exists')
    return parser


def parse_args(argv=None) -> argparse.Namespace:
    parser = build_parser()
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        result = repair_bag(args.bag, force=args.force)
    except BagError as err:
        print(f'error: {err}', file=sys.stderr)
        return 2
    span = ''
    if result.first_ns is not None:
        span = f', {(result.last_ns - result.first_ns) * 1e-9:.3f} s of receive time'
    print(f'repaired {result.bag}: {result.messages} messages recovered{span}')
    if result.error:
        print(f'  reading stopped at a damaged record: {result.error}')
    elif not result.complete_before:
        print('  the file had no footer; every record up to its end was recovered')
    for topic, count in sorted(result.topics.items()):
        print(f'  {topic:32s} {count}')
    print(f'  damaged original kept as {result.original}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
