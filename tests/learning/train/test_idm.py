"""The inverse dynamics model: training on robot walks through the CLI, its
held-out accuracy, and the checks that tie an IDM to its FDN."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from legnav.cli import main
from legnav.learning.models.checkpoint import load_checkpoint
from legnav.log.frame_cache import file_sha256
from legnav.learning.models.idm import IDM, IDMConfig
from toy_world import ToyWorld

FAST = ["--threads", "1", "--quiet"]


@pytest.fixture(autouse=True)
def env(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setenv("LEGNAV_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "legnav_cache"))
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("idm")
    mp = pytest.MonkeyPatch()
    mp.setenv("LEGNAV_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "legnav_cache"))
    world = ToyWorld(n=4, image_size=32)
    world.write_demos(root / "demos" / "a.mcap", episodes=6, seed=0)
    world.write_walks(root / "walks" / "w.mcap", episodes=60, seed=1, max_steps=12)
    fdn, idm = root / "fdn.pt", root / "idm.pt"
    assert (
        main(
            [
                "train",
                "fdn",
                str(root / "demos"),
                "-o",
                str(fdn),
                "--preset",
                "tiny",
                "--steps",
                "5",
                "--batch-size",
                "8",
                *FAST,
            ]
        )
        == 0
    )
    assert main(["train", "idm", "--fdn", str(fdn), str(root / "walks"), "-o", str(idm), "--steps", "300", *FAST]) == 0
    mp.undo()
    return {"root": root, "fdn": fdn, "idm": idm, "walks": root / "walks"}


def test_idm_checkpoint_and_held_out_accuracy(trained: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    ckpt = load_checkpoint(trained["idm"], "idm")
    assert ckpt["step"] == 300 and ckpt["cameras"] == ["robot"]
    assert ckpt["fdn_sha256"] == file_sha256(trained["fdn"])
    assert ckpt["split"]["val"] and ckpt["history"][-1]["val_acc"] > 0
    capsys.readouterr()
    assert (
        main(
            [
                "eval",
                "idm",
                "--fdn",
                str(trained["fdn"]),
                "--idm",
                str(trained["idm"]),
                str(trained["walks"]),
                "--json",
                *FAST,
            ]
        )
        == 0
    )
    result = json.loads(capsys.readouterr().out)
    assert result["n"] > 30 and result["held_out_episodes"] == len(ckpt["split"]["val"])
    # Five actions: chance is 0.2; even a barely trained FDN's features carry the motion.
    assert result["accuracy"] > 0.4, result
    assert sum(map(sum, result["confusion"])) == result["n"]


def test_resume_continues_the_idm(trained: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "idm.pt"
    args = ["train", "idm", "--fdn", str(trained["fdn"]), str(trained["walks"]), "-o", str(out), *FAST]
    assert main([*args, "--steps", "20"]) == 0
    assert main([*args, "--steps", "40", "--resume"]) == 0
    assert load_checkpoint(out, "idm")["step"] == 40


def test_an_idm_needs_the_fdn_it_was_trained_on(
    trained: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = tmp_path / "other_fdn.pt"
    assert (
        main(
            [
                "train",
                "fdn",
                str(trained["root"] / "demos"),
                "-o",
                str(other),
                "--preset",
                "tiny",
                "--steps",
                "1",
                "--batch-size",
                "8",
                "--seed",
                "3",
                *FAST,
            ]
        )
        == 0
    )
    capsys.readouterr()
    code = main(["eval", "idm", "--fdn", str(other), "--idm", str(trained["idm"]), str(trained["walks"]), *FAST])
    assert code == 2 and "another FDN" in capsys.readouterr().err
    # An FDN checkpoint is not an IDM checkpoint.
    code = main(
        ["eval", "idm", "--fdn", str(trained["fdn"]), "--idm", str(trained["fdn"]), str(trained["walks"]), *FAST]
    )
    assert code == 2 and "is a FDN checkpoint, expected IDM" in capsys.readouterr().err


def test_demos_without_a_robot_camera_cannot_train_an_idm(
    trained: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    human_only = ToyWorld(n=4, image_size=32).write_demos(tmp_path / "h.mcap", episodes=2, cameras=("head", "chest"))
    code = main(["train", "idm", "--fdn", str(trained["fdn"]), str(human_only), "-o", str(tmp_path / "i.pt"), *FAST])
    assert code == 2 and "no robot camera" in capsys.readouterr().err


def test_idm_learns_a_fixed_batch() -> None:
    torch.manual_seed(0)
    idm = IDM(IDMConfig(feature_dim=8, hidden=32))
    a, b = torch.randn(40, 8), torch.randn(40, 8)
    y = torch.randint(0, 5, (40,))
    opt = torch.optim.Adam(idm.parameters(), lr=0.0035)
    for _ in range(200):
        loss = torch.nn.functional.cross_entropy(idm(a, b), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert (idm(a, b).argmax(1) == y).float().mean() == 1.0
