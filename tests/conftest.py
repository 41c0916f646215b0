"""Shared fixtures (small real logs written with the real LogWriter) and the grouping of tests under -n."""

from __future__ import annotations

import signal
from pathlib import Path
from typing import Callable

import pytest

import workers  # noqa: F401 - first: under -n, the threads each worker may use
from logfactory import write_walk_log

# A suite started in the background (`... &` from a script) inherits SIGINT ignored, and so would every
# process a test starts: the tests that stop one with Ctrl-C need SIGINT as a terminal delivers it.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture
def walk_log(tmp_path: Path) -> Callable[..., Path]:
    """Factory: walk_log(name="a.mcap", **kwargs) -> path of a fresh log."""

    def make(name: str = "walk.mcap", **kwargs: object) -> Path:
        return write_walk_log(tmp_path / name, **kwargs)  # type: ignore[arg-type]

    return make


#: The longest files (two map builds of ~35 s and the map policy's start, the `real` map ~30 s, mypy on the
#: package ~40 s), run first: under -n the short tests then fill the workers to the end instead of one long
#: test ending the run alone.
LONG_FIRST = ("tests/learning/nav/test_nav_map.py", "tests/learning/nav/test_nav_real.py", "tests/test_types.py")


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under `-n` (pytest-xdist, `--dist loadgroup`), a module- or session-scoped fixture is built once per
    worker that runs a test using it: the tests of a module that use one go to one worker (an
    `xdist_group` of the module), unless they name their own group."""
    here = Path(__file__).resolve().parent
    for item in items:
        if item.get_closest_marker("xdist_group") is not None:
            continue
        info = getattr(item, "_fixtureinfo", None)
        if info is None:
            continue
        shared = any(  # pytest's own (tmp_path_factory, ...) are cheap: only the fixtures written here count
            defs
            and defs[-1].scope in ("module", "package", "session")
            and here in Path(defs[-1].func.__code__.co_filename).resolve().parents
            for defs in info.name2fixturedefs.values()
        )
        if shared:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))
    rank = {path: i for i, path in enumerate(LONG_FIRST)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::", 1)[0], len(rank)))
