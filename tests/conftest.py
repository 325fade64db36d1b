"""Fixtures shared by the graph tests."""
from __future__ import annotations

import pytest

from graphutil import new_domain_id


@pytest.fixture
def domain_id() -> int:
    """This test's own ROS domain (see graphutil.new_domain_id)."""
    return new_domain_id()
