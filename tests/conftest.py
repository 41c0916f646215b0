"""Shared fixtures: small real logs written with the real LogWriter."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import pytest

from logfactory import write_walk_log


@pytest.fixture
def walk_log(tmp_path: Path) -> Callable[..., Path]:
    """Factory: walk_log(name="a.mcap", **kwargs) -> path of a fresh log."""

    def make(name: str = "walk.mcap", **kwargs: object) -> Path:
        return write_walk_log(tmp_path / name, **kwargs)  # type: ignore[arg-type]

    return make
