"""Labellers: the flow classifier on known motions, sidecars that never touch the
log, merging with existing (GUI) labels, and `legnav eval labels`."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from legnav.cli import main
from legnav.learning.labels.flow_labels import classify, measure
from legnav.log.frame_cache import file_sha256
from legnav.log.labels import Label, write_labels
from toy_world import ToyWorld
from legnav.log import LogReader, labels_path, read_steps
from legnav.schemas import Action, LogKind, Source, topics

FAST = ["--threads", "1", "--quiet"]


@pytest.fixture(autouse=True)
def env(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setenv("LEGNAV_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "legnav_cache"))
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def _texture() -> np.ndarray:
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur((rng.random((256, 256)) * 255).astype(np.uint8), (0, 0), 3)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX)


def _view(img: np.ndarray, dx: float = 0.0, scale: float = 1.0) -> np.ndarray:
    m = cv2.getRotationMatrix2D((128, 128), 0, scale)
    m[0, 2] += dx
    return cv2.warpAffine(img, m, (256, 256))[64:192, 64:192]


@pytest.mark.parametrize(
    "motion, expected",
    [
        ({"scale": 1.1}, Action.FORWARD),  # expansion
        ({"scale": 1 / 1.1}, Action.BACKWARD),  # contraction
        ({"dx": 10}, Action.LEFT),  # the scene moves right when the camera turns left
        ({"dx": -10}, Action.RIGHT),
        ({"dx": 40}, Action.LEFT),  # a turn larger than Farneback's pyramid follows alone
        ({}, Action.STAY),
    ],
)
def test_flow_classifier_on_known_motions(motion: dict[str, float], expected: Action) -> None:
    tex = _texture()
    action, confidence = classify(measure(_view(tex), _view(tex, **motion)))
    assert action == expected and 0.5 < confidence <= 1.0


@pytest.fixture
def demos(tmp_path: Path) -> Path:
    return ToyWorld(n=4, image_size=32).write_demos(tmp_path / "demos" / "d.mcap", episodes=4, seed=0)


def test_flow_labels_leave_the_log_untouched(demos: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = file_sha256(demos), demos.stat().st_mtime_ns
    assert main(["label", "flow", str(demos.parent), "--quiet"]) == 0
    assert (file_sha256(demos), demos.stat().st_mtime_ns) == before
    sidecar = labels_path(demos)
    with LogReader(sidecar) as r:
        meta = r.metadata
        assert meta.kind == LogKind.LABELS
        assert meta.extra["labels_for"] == demos.name and meta.extra["log_sha256"] == before[0]
        n_messages = sum(1 for _ in r.messages([topics.LABEL]))
        assert not list(r.messages([topics.ACTION]))  # apart from the log's own actions
        label_times = sorted({m.log_time_ns for m in r.messages([topics.LABEL])})
    steps = read_steps(demos, with_frames=False)
    # each label sits at its step's log time, so opened beside the log it lines up with it
    assert set(label_times) <= {s.log_time_ns for s in steps}
    with_expert = [s for s in steps if Source.EXPERT in s.actions]
    assert n_messages == len(with_expert)
    for s in steps:
        # Every step followed by another of its episode is labelled; the last ones are not.
        assert (Source.FLOW in s.actions) == (Source.EXPERT in s.actions)
    agree = np.mean([s.actions[Source.FLOW].action == s.actions[Source.EXPERT].action for s in with_expert])
    assert agree > 0.5, agree  # chance is 0.2
    capsys.readouterr()
    assert main(["eval", "labels", str(demos), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["flow"]["accuracy"] == pytest.approx(agree) and result["flow"]["coverage"] == 1.0


def test_existing_gui_labels_survive_and_relabelling_replaces(demos: Path) -> None:
    steps = read_steps(demos, with_frames=False)
    gui = [Label(steps[0].index, steps[0].stamp_ns, Action.STAY, 1.0)]
    write_labels(demos, gui, Source.GUI)
    assert main(["label", "flow", str(demos), "--quiet"]) == 0
    assert main(["label", "flow", str(demos), "--quiet"]) == 0
    with LogReader(labels_path(demos)) as r:
        sources = [msg.source for _, msg in r.decoded([topics.LABEL])]
    assert sources.count(int(Source.GUI)) == 1
    assert sources.count(int(Source.FLOW)) == sum(1 for s in steps if Source.EXPERT in s.actions)
    first = read_steps(demos, with_frames=False)[0]
    assert first.actions[Source.GUI].action == Action.STAY
    assert first.label().source == Source.GUI  # GUI over IDM over FLOW


def test_idm_labels_with_confidence(demos: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    world = ToyWorld(n=4, image_size=32)
    walks = world.write_walks(tmp_path / "walks" / "w.mcap", episodes=20, seed=1, max_steps=10)
    fdn, idm = tmp_path / "fdn.pt", tmp_path / "idm.pt"
    assert (
        main(
            ["train", "fdn", str(demos), "-o", str(fdn), "--preset", "tiny", "--steps", "2", "--batch-size", "8", *FAST]
        )
        == 0
    )
    assert main(["train", "idm", "--fdn", str(fdn), str(walks), "-o", str(idm), "--steps", "50", *FAST]) == 0
    before = file_sha256(demos)
    capsys.readouterr()
    assert main(["label", "idm", "--fdn", str(fdn), "--idm", str(idm), str(demos.parent), *FAST]) == 0
    assert "source IDM" in capsys.readouterr().out
    assert file_sha256(demos) == before
    labelled = [s for s in read_steps(demos, with_frames=False) if Source.IDM in s.actions]
    assert len(labelled) == sum(1 for s in read_steps(demos, with_frames=False) if Source.EXPERT in s.actions)
    confidences = [s.actions[Source.IDM].confidence for s in labelled]
    assert all(0.2 <= c <= 1.0 for c in confidences) and len(set(confidences)) > 1
    capsys.readouterr()
    assert main(["eval", "labels", str(demos), "--source", "idm"]) == 0
    assert "idm: accuracy" in capsys.readouterr().out


def test_eval_labels_errors(demos: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", "labels", str(demos)]) == 2
    assert "no gui, idm, flow labels" in capsys.readouterr().err
    assert main(["eval", "labels", str(demos), "--source", "nose"]) == 2
    assert "unknown action source" in capsys.readouterr().err
