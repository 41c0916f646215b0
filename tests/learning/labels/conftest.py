"""Label GUI servers started by a test, each stopped when it ends."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from servers import Server


@pytest.fixture
def server_factory() -> Iterator:
    started: list[Server] = []

    def start(log: Path) -> Server:
        s = Server(log)
        started.append(s)
        return s

    yield start
    for s in started:
        s.stop()
