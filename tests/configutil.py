"""The stack's configuration for a test: config/ with a few keys changed.

One helper for every offline test that needs a variant of the default files, so a
test states only the keys it changes (``run.<key>``, the ``/**`` section, the plant's
section, or a whole override tree).
"""
from __future__ import annotations

from rehab_config.schema import StackConfig, load_config, merge_trees


def stack_config(*trees: dict, shared: dict | None = None, plant: dict | None = None,
                 **run) -> StackConfig:
    """config/ overridden by ``trees`` (in order), then ``shared`` merged into the
    ``/**`` section, ``plant`` into the plant's and ``run`` into ``/**`` ``run``."""
    overrides: dict = {}
    for tree in (*trees, {'/**': shared or {}}, {'plant': plant or {}}, {'/**': {'run': run}}):
        overrides = merge_trees(overrides, tree)
    return load_config(overrides=overrides)
