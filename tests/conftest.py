"""Fixtures shared by the graph tests."""
from __future__ import annotations

import functools
from pathlib import Path

import pytest

from graphutil import new_domain_id


@pytest.fixture
def domain_id() -> int:
    """This test's own ROS domain (see graphutil.new_domain_id)."""
    return new_domain_id()


@functools.cache
def _claims_domains(module_file: str) -> bool:
    return 'new_domain_id()' in Path(module_file).read_text()


def pytest_collection_modifyitems(items) -> None:
    """A test that needs a ROS domain starts ROS processes: it is a graph test, whether
    or not it says so (``make check`` leaves graph tests out)."""
    for item in items:
        module_file = getattr(getattr(item, 'module', None), '__file__', None)
        needs_domain = 'domain_id' in getattr(item, 'fixturenames', ()) or (
            module_file is not None and _claims_domains(module_file))
        if needs_domain and not item.get_closest_marker('graph'):
            item.add_marker(pytest.mark.graph)
