"""The sim world the link tests drive (one per test module)."""

from __future__ import annotations

from typing import Any

import pytest


@pytest.fixture(scope="module")
def world() -> Any:
    from legnav.sim import make_world

    return make_world("navworld", seed=0, image_size=64)
