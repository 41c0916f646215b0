"""mypy on the package is clean (the config is pyproject's [tool.mypy]).

The repository root is the `legnav` package, so the checkout is linked as `legnav` in a
temporary folder and checked from there, with its own cache."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_mypy_is_clean(tmp_path: Path) -> None:
    (tmp_path / "legnav").symlink_to(ROOT, target_is_directory=True)
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "mypy",
            "-p",
            "legnav",
            "--config-file",
            str(ROOT / "pyproject.toml"),
            "--cache-dir",
            str(tmp_path / "cache"),
            "--no-error-summary",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    assert "legnav" not in run.stdout  # no error names a module
