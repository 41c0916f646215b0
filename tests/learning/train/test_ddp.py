"""Scale-out: two DDP ranks on CPU (gloo, under torchrun) train the FDN a few
steps and end with identical weights; only rank 0 writes the checkpoint."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from legnav.learning.models.checkpoint import load_checkpoint
from legnav.learning.models.fdn import FDN, FDNConfig
from toy_world import ToyWorld

WORKER = """
import os, sys
from pathlib import Path
import torch
from legnav.learning.train.fdn import TrainFDNOptions, train_fdn

logs, out = sys.argv[1], Path(sys.argv[2])
result = train_fdn(TrainFDNOptions(
    logs=[logs], output=out / "fdn.pt", preset="tiny", loss=sys.argv[3], steps=3, batch_size=8,
    threads=1, precision="fp32", progress=False,
))
torch.save(result.model.state_dict(), out / f"rank{os.environ['RANK']}.pt")
"""


def _env(tmp_path: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(OMP_NUM_THREADS="1", GLOO_SOCKET_IFNAME="lo", LEGNAV_CACHE_DIR=str(tmp_path / "cache"))
    return env


def _torchrun(*args: str) -> list[str]:
    return [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", *args]


@pytest.fixture
def demos(tmp_path: Path) -> Path:
    return ToyWorld(n=4, image_size=32).write_demos(tmp_path / "demos" / "d.mcap", episodes=6, seed=0)


@pytest.mark.parametrize("loss", ["cycle", pytest.param("triplet", marks=pytest.mark.slow)])
def test_two_gloo_ranks_end_with_identical_weights(demos: Path, tmp_path: Path, loss: str) -> None:
    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    out = tmp_path / "out"
    out.mkdir()
    proc = subprocess.run(
        _torchrun(str(script), str(demos), str(out), loss),
        env=_env(tmp_path),
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    r0 = torch.load(out / "rank0.pt", weights_only=True)
    r1 = torch.load(out / "rank1.pt", weights_only=True)
    assert r0.keys() == r1.keys()
    for name in r0:
        assert torch.equal(r0[name], r1[name]), name
    ckpt = load_checkpoint(out / "fdn.pt", "fdn")
    assert ckpt["step"] == 3 and ckpt["world_size"] == 2
    for name, w in ckpt["model"].items():
        assert torch.equal(w, r0[name]), name
    # The ranks trained (weights moved from the shared seed-0 initialisation).
    torch.manual_seed(0)
    init = FDN(FDNConfig.from_dict(ckpt["config"])).state_dict()
    assert any(not torch.equal(init[n], r0[n]) for n in r0)
    assert not list(out.glob(".*tmp*")), "only rank 0 writes, atomically"


@pytest.mark.slow
def test_the_cli_runs_unchanged_under_torchrun(demos: Path, tmp_path: Path) -> None:
    out = tmp_path / "fdn.pt"
    cmd = _torchrun("-m", "legnav", "train", "fdn", str(demos), "-o", str(out), "--preset", "tiny", "--steps", "4",
                    "--batch-size", "8", "--threads", "1", "--quiet")  # fmt: skip
    proc = subprocess.run(cmd, env=_env(tmp_path), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert load_checkpoint(out, "fdn")["world_size"] == 2
    assert proc.stderr.count("saved ") == 1, "only rank 0 reports and writes"


@pytest.mark.slow
def test_train_idm_runs_under_torchrun(demos: Path, tmp_path: Path) -> None:
    from legnav.cli import main

    world = ToyWorld(n=4, image_size=32)
    walks = world.write_walks(tmp_path / "walks" / "w.mcap", episodes=20, seed=1, max_steps=10)
    fdn, idm = tmp_path / "fdn.pt", tmp_path / "idm.pt"
    os.environ["LEGNAV_CACHE_DIR"] = str(tmp_path / "cache")
    try:
        assert (
            main(
                [
                    "train",
                    "fdn",
                    str(demos),
                    "-o",
                    str(fdn),
                    "--preset",
                    "tiny",
                    "--steps",
                    "1",
                    "--batch-size",
                    "8",
                    "--threads",
                    "1",
                    "--quiet",
                ]
            )
            == 0
        )
    finally:
        del os.environ["LEGNAV_CACHE_DIR"]
    cmd = _torchrun("-m", "legnav", "train", "idm", "--fdn", str(fdn), str(walks), "-o", str(idm), "--steps", "20",
                    "--threads", "1", "--quiet")  # fmt: skip
    proc = subprocess.run(cmd, env=_env(tmp_path), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ckpt = load_checkpoint(idm, "idm")
    assert ckpt["world_size"] == 2 and ckpt["step"] == 20
