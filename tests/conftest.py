"""Fixtures shared by several test files (one definition each)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from served import Server


@pytest.fixture
def server(tmp_path: Path) -> Iterator[Server]:
    """A ``humantrack serve`` process of this test's own (it may be killed); stopped afterwards.

    A test file that defines its own ``server`` fixture (test_report_routes.py) uses that one."""
    s = Server(tmp_path)
    s.start()
    yield s
    s.stop()
