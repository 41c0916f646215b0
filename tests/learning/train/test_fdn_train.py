"""`legnav train fdn` end to end on toy-world logs: checkpoints, --resume, the
rerun recording, and the errors a user can make."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from legnav.cli import main
from legnav.learning.models.checkpoint import load_checkpoint
from toy_world import ToyWorld

TINY = ["--preset", "tiny", "--batch-size", "8", "--threads", "1", "--precision", "fp32", "--quiet"]


@pytest.fixture(autouse=True)
def restore_threads():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("fdn_demos")
    world = ToyWorld(n=4, image_size=32)
    world.write_demos(root / "a.mcap", episodes=5, seed=0)
    world.write_demos(root / "more" / "b.mcap", episodes=5, seed=1)
    return root


@pytest.fixture(autouse=True)
def cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LEGNAV_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "legnav_cache"))


def test_train_writes_a_checkpoint_and_resume_continues_exactly(demos: Path, tmp_path: Path) -> None:
    a, b = tmp_path / "a.pt", tmp_path / "b.pt"
    assert main(["train", "fdn", str(demos), "-o", str(a), "--steps", "6", *TINY]) == 0
    full = load_checkpoint(a, "fdn")
    assert full["step"] == 6 and full["config"]["loss"] == "cycle" and full["preset"] == "tiny"
    assert full["cameras"] == ["head", "chest", "waist"], "the robot camera must stay unseen"
    assert full["split"]["val"] and not set(full["split"]["val"]) & set(full["split"]["train"])
    assert full["optimizer"]["state"], "optimiser state is saved"

    assert main(["train", "fdn", str(demos), "-o", str(b), "--steps", "3", *TINY]) == 0
    assert load_checkpoint(b, "fdn")["step"] == 3
    assert main(["train", "fdn", str(demos), "-o", str(b), "--steps", "6", "--resume", *TINY]) == 0
    resumed = load_checkpoint(b, "fdn")
    assert resumed["step"] == 6
    assert resumed["split"] == full["split"]
    # Batches are a function of the step, so 3 + 3 resumed steps equal 6 straight ones.
    for name, w in full["model"].items():
        torch.testing.assert_close(resumed["model"][name], w, rtol=1e-4, atol=1e-5, msg=name)


def test_rerun_recording_holds_loss_curves_and_figure6(demos: Path, tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    rrd = tmp_path / "train.rrd"
    args = ["train", "fdn", str(demos), "-o", str(tmp_path / "m.pt"), "--steps", "4", "--loss", "cycle+triplet"]
    assert main([*args, "--rerun", str(rrd), "--figure-every", "2", *TINY]) == 0
    rows: dict[str, int] = {}
    shapes = []
    for chunk in RrdReader(rrd).stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
        if chunk.entity_path == "/fdn/figure6":
            batch = chunk.to_record_batch()
            fmt = batch.column("Image:format")[0].as_py()[0]
            shapes.append((fmt["height"], fmt["width"]))
    assert rows.get("/train/loss", 0) >= 1 and rows.get("/train/triplet", 0) >= 1
    assert rows.get("/fdn/figure6", 0) == 2  # steps 2 and 4
    # Rows are samples (up to 4), columns I_i^p | I_j^q | I_i^q | prediction.
    assert shapes[0] == (4 * 32, 4 * 32)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--preset", "huge"], "--preset must be one of"),
        (["--loss", "l2"], "--loss must be one of"),
        (["--steps", "0"], "argument --steps: expected an integer in 1.."),
        (["--cameras", "head,nose"], "nose"),
    ],
)
def test_bad_flags_are_one_line_errors(
    demos: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    code = main(["train", "fdn", str(demos), "-o", str(tmp_path / "x.pt"), "--quiet", "--threads", "1", *extra])
    err = capsys.readouterr().err.strip()
    assert code == 2 and message in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "x.pt").exists()


def test_empty_log_set_existing_output_and_resume_without_checkpoint(
    demos: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["train", "fdn", str(empty), "-o", str(tmp_path / "x.pt"), "--quiet"]) == 2
    assert "holds no .mcap logs" in capsys.readouterr().err
    out = tmp_path / "exists.pt"
    out.write_bytes(b"keep me")
    assert main(["train", "fdn", str(demos), "-o", str(out), "--quiet"]) == 2
    assert "--resume" in capsys.readouterr().err and out.read_bytes() == b"keep me"
    assert main(["train", "fdn", str(demos), "-o", str(tmp_path / "new.pt"), "--resume", "--quiet"]) == 2
    assert "does not exist yet" in capsys.readouterr().err
    assert main(["train", "fdn", str(demos), "-o", str(out), "--resume", "--quiet"]) == 2
    assert "not a legnav checkpoint" in capsys.readouterr().err


def test_robot_only_logs_cannot_train_an_fdn(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    walks = ToyWorld(n=4, image_size=32).write_walks(tmp_path / "w.mcap", episodes=2, seed=0)
    assert main(["train", "fdn", str(walks), "-o", str(tmp_path / "x.pt"), "--quiet", *TINY[:2]]) == 2
    assert "two or more cameras" in capsys.readouterr().err


def test_help_shows_an_example(capsys: pytest.CaptureFixture[str]) -> None:
    for cmd in (
        ["train", "fdn"],
        ["train", "idm"],
        ["label", "idm"],
        ["label", "flow"],
        ["eval", "fdn"],
        ["eval", "idm"],
        ["eval", "labels"],
    ):
        with pytest.raises(SystemExit) as e:
            main([*cmd, "--help"])
        assert e.value.code == 0
        out = capsys.readouterr().out
        assert f"legnav {' '.join(cmd)} " in out.split("Example:")[1], cmd


def test_eval_fdn_reports_retrieval_and_reconstruction(
    demos: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    from legnav.learning.data.datasets import Split, StepTable
    from legnav.learning.evaluation.metrics import fdn_retrieval
    from legnav.learning.models.fdn import load_fdn

    out = tmp_path / "m.pt"
    assert main(["train", "fdn", str(demos), "-o", str(out), "--steps", "2", "--val-fraction", "0.5", *TINY]) == 0
    capsys.readouterr()
    assert (
        main(
            [
                "eval",
                "fdn",
                "--fdn",
                str(out),
                str(demos),
                "--k",
                "5",
                "--samples",
                "16",
                "--json",
                "--threads",
                "1",
                "--quiet",
            ]
        )
        == 0
    )
    result = json.loads(capsys.readouterr().out)
    # The robot camera (never trained on) queries each training camera.
    assert [(r["query"], r["gallery"]) for r in result["retrieval"]] == [
        ("robot", c) for c in ("head", "chest", "waist")
    ]
    for r in result["retrieval"]:
        assert 0.0 <= r["top1"] <= 1.0 and r["chance"] == 0.2 and r["states"] >= 5
    rec = result["reconstruction"]
    assert rec["samples"] == 16 and 0 < rec["l1"] < 1 and 0 < rec["copy_state_image_l1"] < 1

    fdn, payload = load_fdn(out)
    table = StepTable.load([demos], size=32, progress=False)
    held = Split.from_dict(payload["split"]).held_out(table.episodes())
    assert set(held) == set(payload["split"]["val"])
    # A camera against itself finds every state (identical features); across cameras an
    # untrained F does worse.
    same = fdn_retrieval(
        fdn, table, episodes=held, query_camera="head", gallery_camera="head", k=5, device=torch.device("cpu")
    )
    assert same.top1 == 1.0
    assert main(["eval", "fdn", "--fdn", str(out), str(demos), "--k", "100000", "--quiet", "--threads", "1"]) == 2
    assert "distinct held-out states" in capsys.readouterr().err


def test_a_time_budget_stops_and_saves_the_last_step(demos: Path, tmp_path: Path) -> None:
    out = tmp_path / "budget.pt"
    assert (
        main(["train", "fdn", str(demos), "-o", str(out), "--steps", "100000", "--cpu-time-limit", "0.5", *TINY]) == 0
    )
    ckpt = load_checkpoint(out, "fdn")
    assert 1 <= ckpt["step"] < 100000
    assert ckpt["history"][-1]["step"] == ckpt["step"] and "val_loss" in ckpt["history"][-1]
    assert ckpt["train_cpu_s"] >= 0.5
