"""Fixtures shared by the packages' node tests (src/<pkg>/test)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from rclpy.context import Context

from eha_common import testing


@pytest.fixture
def ctx() -> Iterator[Context]:
    """A private rclpy Context on a random domain (localhost discovery), shut down after the test."""
    with testing.private_context() as c:
        yield c
