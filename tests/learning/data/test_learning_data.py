"""Datasets from log folders: the frame cache, episode splits, aligned FDN samples,
IDM transitions and imitation windows, on real MCAP logs of the toy world."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from legnav.learning.data.datasets import (
    AlignedPairs,
    ImitationWindows,
    StepTable,
    split_episodes,
    transitions,
)
from legnav.log.frame_cache import decode_frame, default_cache_dir
from toy_world import ToyState, ToyWorld
from legnav.log import read_steps
from legnav.schemas import Action, Role, Source

SIZE = 32


@pytest.fixture(scope="module")
def world() -> ToyWorld:
    return ToyWorld(n=5, image_size=SIZE)


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory, world: ToyWorld) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("toy")
    world.write_demos(root / "demos" / "a.mcap", episodes=4, seed=0)
    world.write_demos(root / "demos" / "sub" / "b.mcap", episodes=3, seed=1)
    world.write_walks(root / "walks" / "w.mcap", episodes=6, seed=2, max_steps=8)
    return {"root": root, "demos": root / "demos", "walks": root / "walks"}


def state_of(world: ToyWorld, pose: tuple[float, float, float]) -> ToyState:
    x, y, yaw = pose
    ih = round(math.degrees(yaw) / world.turn_deg) % 12
    return ToyState(int(x / world.cell_m), int(y / world.cell_m), ih)


def test_frame_cache_decodes_once_and_keys_by_content(logs: dict[str, Path], world: ToyWorld, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    first = StepTable.load([logs["demos"]], size=SIZE, cache_dir=cache, progress=False)
    n_frames = sum(len(s.rows) for s in first.steps)
    assert first.decoded == n_frames > 0
    second = StepTable.load([logs["demos"]], size=SIZE, cache_dir=cache, progress=False)
    assert second.decoded == 0, "a second load must read the memmap, not decode JPEG"
    assert isinstance(second.stores[0].frames, np.memmap)
    # The cached pixels are the decoded JPEG of that very step and camera.
    views = read_steps(first.logs[0])
    v = views[3]
    sid = next(i for i, s in enumerate(second.steps) if s.log_id == 0 and s.index == v.index)
    np.testing.assert_array_equal(second.image(sid, "head"), decode_frame(v.frames["head"].data, SIZE))
    # Another size is another entry; a changed log is another key.
    assert StepTable.load([logs["demos"]], size=16, cache_dir=cache, progress=False).decoded == n_frames
    changed = tmp_path / "c.mcap"
    world.write_demos(changed, episodes=1, seed=5)
    assert StepTable.load([changed], size=SIZE, cache_dir=cache, progress=False).decoded > 0
    changed.unlink()
    world.write_demos(changed, episodes=1, seed=6)
    assert StepTable.load([changed], size=SIZE, cache_dir=cache, progress=False).decoded > 0


def test_cache_dir_follows_the_environment(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, logs: dict[str, Path]
) -> None:
    monkeypatch.setenv("LEGNAV_CACHE_DIR", str(tmp_path))
    assert default_cache_dir() == tmp_path / "frames"
    StepTable.load([logs["walks"]], size=SIZE, progress=False)
    assert list((tmp_path / "frames").glob("*.u8"))


def test_split_is_deterministic_and_by_episode(logs: dict[str, Path], tmp_path: Path) -> None:
    table = StepTable.load([logs["demos"]], size=SIZE, cache_dir=tmp_path, progress=False)
    episodes = table.episodes()
    assert len(episodes) == 7
    a = split_episodes(episodes, val_fraction=0.3, seed=0)
    b = split_episodes(list(reversed(episodes)), val_fraction=0.3, seed=0)
    assert set(a.val) == set(b.val) and a.val
    assert not set(a.train) & set(a.val) and set(a.train) | set(a.val) == set(episodes)
    # Held out means every step of that episode; the dict round-trips.
    assert a.held_out(episodes) == [e for e in episodes if e in set(a.val)]
    assert type(a).from_dict(a.to_dict()) == a
    assert any(split_episodes(episodes, val_fraction=0.3, seed=s).val != a.val for s in range(1, 6))


def test_aligned_pairs_give_the_same_state_from_two_cameras(
    logs: dict[str, Path], world: ToyWorld, tmp_path: Path
) -> None:
    table = StepTable.load([logs["demos"]], size=SIZE, cache_dir=tmp_path, progress=False)
    human = table.cameras(Role.HUMAN)
    assert human == ["head", "chest", "waist"]
    pairs = AlignedPairs(table, cameras=human, episodes=table.episodes())
    assert len(pairs) == len(table.steps)
    batch = pairs.batch(list(range(16)), np.random.default_rng(0))
    assert batch.images.shape == (16, 4, SIZE, SIZE, 3) and batch.images.dtype == np.uint8
    for b, (i, j, p, q) in enumerate(batch.keys):
        assert p != q and table.steps[i].state_id != table.steps[j].state_id
        si, sj = state_of(world, table.steps[i].pose), state_of(world, table.steps[j].pose)
        # I_i^p, I_j^q, I_i^q, I_j^p are the world's views of those states (JPEG error only).
        for img, (s, cam) in zip(batch.images[b], [(si, p), (sj, q), (si, q), (sj, p)]):
            assert np.abs(img.astype(int) - world.render(s, cam).astype(int)).mean() < 6
        assert batch.state_ids[b].tolist() == [table.steps[i].state_id, table.steps[j].state_id]


def test_transitions_are_consecutive_robot_steps_without_blocked_moves(
    logs: dict[str, Path], world: ToyWorld, tmp_path: Path
) -> None:
    table = StepTable.load([logs["walks"]], size=SIZE, cache_dir=tmp_path, progress=False)
    assert table.cameras(Role.ROBOT) == ["robot"]
    items = transitions(table, cameras=["robot"])
    views = read_steps(table.logs[0], with_frames=False)
    actions = [v.actions[Source.EXPERT] for v in views if Source.EXPERT in v.actions]
    assert len(items) == sum(not a.blocked for a in actions) and any(a.blocked for a in actions)
    for t in items:
        a, b = table.steps[t.step], table.steps[t.next_step]
        assert a.episode == b.episode and b.stamp_ns > a.stamp_ns
        assert world.move(state_of(world, a.pose), t.action) == (state_of(world, b.pose), False)
    with_blocked = transitions(table, cameras=["robot"], include_blocked=True)
    assert len(with_blocked) == len(actions)


def test_imitation_windows_cover_every_horizon(logs: dict[str, Path], tmp_path: Path) -> None:
    table = StepTable.load([logs["demos"]], size=SIZE, cache_dir=tmp_path, progress=False)
    H = 3
    windows = ImitationWindows(
        table, horizon=H, sources=[Source.EXPERT], start_cameras=["head", "chest"], goal_cameras=["waist"]
    )
    expected = 0
    for ids in table.episode_steps().values():
        n_actions = len(ids) - 1
        expected += sum(min(H, n_actions - i) for i in range(n_actions))
    assert len(windows) == expected
    for w in windows.windows[:20]:
        assert 1 <= w.horizon <= H and len(w.steps) == w.horizon + 1
        assert [table.steps[s].action([Source.EXPERT]).action for s in w.steps[:-1]] == list(w.actions)
    b = windows.batch(list(range(8)), np.random.default_rng(0))
    assert b.start.shape == (8, SIZE, SIZE, 3) and b.actions.shape == (8, H)
    assert (b.mask.sum(1) == b.horizon).all()
    assert (b.actions[~b.mask] == int(Action.STAY)).all()
    # Without labels of the asked source there are no windows.
    assert len(ImitationWindows(table, horizon=H, sources=[Source.IDM], start_cameras=["head"])) == 0
