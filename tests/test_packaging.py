"""The repo root is the `legnav` package: a wheel installs it with every sub-package."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]


def test_wheel_holds_the_package_and_imports(tmp_path: Path) -> None:
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp_path),
            str(ROOT),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    (wheel,) = tmp_path.glob("legnav-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for must in (
        "legnav/__init__.py",
        "legnav/cli.py",
        "legnav/log/writer.py",
        "legnav/log/reader.py",
        "legnav/schemas/msg/NavAction.msg",
        "legnav/sim/__init__.py",
        "legnav/learning/__init__.py",
        "legnav/learning/models/fdn.py",
        "legnav/learning/labels/gui/static/index.html",
        "legnav/replay/_rerun/native.py",
        "legnav/convert/lerobot_export.py",
        "legnav/pipelines/demo.py",
        "legnav/robot_link/__init__.py",
    ):
        assert must in names, must
    assert not any(n.startswith("legnav/tests/") for n in names)
    # every folder of the package with an __init__.py is in the wheel: pyproject's list is whole
    outside = {"tests", "bench", "studies", "build", "docs"}
    for init in ROOT.rglob("__init__.py"):
        rel = init.relative_to(ROOT)
        if rel.parts[0] in outside or any(p.startswith(".") for p in rel.parts):
            continue
        assert f"legnav/{rel.as_posix()}" in names, f"{rel.parent}/ is missing from pyproject's package list"
    site = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site), str(wheel)],
        check=True,
        timeout=300,
    )
    probe = (
        "import legnav, legnav.recorder, legnav.replay, legnav.convert, legnav.schemas; "
        "from legnav.schemas import typestore; typestore(); print(legnav.__file__)"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"},
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().startswith(str(site))


def test_editable_install_resolves_to_this_checkout() -> None:
    import legnav
    import legnav.recorder

    assert Path(legnav.__file__).resolve().parent == ROOT
    assert Path(legnav.recorder.__file__).resolve().parent == ROOT / "recorder"
