#!/usr/bin/env python3
"""Start the rehab node graph (plant, reference, observer, controller) as processes.

    python scripts/bringup.py --mode output_feedback            # sim lockstep, 40 s

The graph's logic is the package rehab_bringup (``ros2 run rehab_bringup bringup``
after colcon build); this file only runs it from a checkout.
"""
import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import sys

from rehab_bringup.bringup import build_parser, main  # noqa: F401  (build_parser: the docs)

if __name__ == '__main__':
    sys.exit(main())
