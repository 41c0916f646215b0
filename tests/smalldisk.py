"""A real small filesystem for disk-full tests: a tmpfs of a few hundred KiB mounted
on a temporary folder (needs root; tests that use it skip where mounting is not allowed)."""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest


@contextlib.contextmanager
def small_disk(where: Path, size_kib: int) -> Iterator[Path]:
    """A folder under `where` on its own tmpfs of `size_kib` KiB; unmounted after."""
    mount = shutil.which("mount")
    if mount is None or os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root and mount(8)")
    path = where / f"disk{size_kib}k"
    path.mkdir()
    got = subprocess.run(
        [mount, "-t", "tmpfs", "-o", f"size={size_kib}k", "tmpfs", str(path)],
        capture_output=True,
        text=True,
        timeout=30,
    )
    if got.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {got.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True, timeout=30)


def fill(disk: Path, leave_kib: int) -> None:
    """Fill `disk` until about `leave_kib` KiB are free."""
    st = os.statvfs(disk)
    free = st.f_bavail * st.f_frsize
    blob = disk / "filler.bin"
    with open(blob, "wb") as f:
        f.write(b"\0" * max(0, free - leave_kib * 1024))
