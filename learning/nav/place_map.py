"""A metric place map from logs: human demonstrations dead-reckoned through their labels.

    >>> table = StepTable.load(["logs/navworld/human"], size=32)
    >>> pmap = build_place_map(table, world="navworld", labels=("idm",))
    >>> pmap.save("navworld.map.npz"); PlaceMap.load("navworld.map.npz")

How it is made, with no pose from the logs:

1. **Places.** Steps whose human views are the same images (every camera) are one
   place: a person who walks through the same spot twice sees the same thing. In
   the sim the same state renders the same pixels, so this merge is exact; it is the
   one place-recognition step that compares views of one camera with each other.
2. **Transitions.** Consecutive steps of an episode, joined by the step's action
   (a label: GUI, IDM or FLOW, or an action the log records itself).
3. **Coordinates.** Every place gets a lattice pose (ix, iy, ih) in one map frame by
   growing from a well-connected root: each transition from a placed place votes,
   through the robot's odometry (odometry.py), for the pose of the next one, and the
   unplaced place with the strongest agreeing votes is placed first. A wrong label
   is one vote against the many of the other paths through the same places, so it
   is outvoted and its transition marked inconsistent instead of bending the map.
   Odometry depends on the absolute heading (the cell grid's diagonals), so each
   root heading is tried and the one whose map agrees with most transitions is kept.

The map keeps, per place, the views' features for localisation (features.py) and the
transitions it was built from; `legnav map show` draws it in rerun.
"""

from __future__ import annotations

import heapq
import json
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import LegnavError, UsageError
from ...schemas import Action, Source
from .features import PixelFeatures
from .odometry import Odometry

MAP_FORMAT = 1


class MapError(LegnavError):
    """A map file that cannot be used."""


@dataclass
class PlaceMap:
    """Places with lattice poses in one map frame, their views' features, and transitions."""

    world: str
    cameras: list[str]
    coords: np.ndarray
    """(P, 3) int64 (ix, iy, ih) per place in the map frame."""
    features: np.ndarray
    """(P, C, D) float32 unit features per place and camera (zeros where `has_view` is False)."""
    has_view: np.ndarray
    """(P, C) bool."""
    edges: np.ndarray
    """(E, 4) int64: from place, action, to place, consistent (1) or not (0) with the coordinates."""
    feature_spec: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    true_poses: np.ndarray | None = None
    """(P, 3) float x, y, yaw from the logs' /pose, for diagnostics only (never used to navigate)."""

    @property
    def odometry(self) -> Odometry:
        return Odometry.for_world(self.world)

    def __len__(self) -> int:
        return len(self.coords)

    # -- files ---------------------------------------------------------------------------

    def save(self, path: str | Path) -> Path:
        """Write one .npz (through a temporary file, so a failed save leaves no half map)."""
        path = Path(path)
        if path.suffix != ".npz":
            raise UsageError(f"{path}: a map is saved as .npz")
        meta = {"format": MAP_FORMAT, "world": self.world, "cameras": self.cameras,
                "feature_spec": self.feature_spec, "info": self.info}
        arrays = dict(coords=self.coords, features=self.features, has_view=self.has_view, edges=self.edges,
                      meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8))
        if self.true_poses is not None:
            arrays["true_poses"] = self.true_poses
        tmp = path.with_name(f".{path.name}.tmp")
        try:
            with open(tmp, "wb") as f:
                np.savez(f, **arrays)
            tmp.replace(path)
        except OSError as e:
            tmp.unlink(missing_ok=True)
            raise LegnavError(f"{path}: cannot write the map ({e.strerror or e})") from None
        return path

    @classmethod
    def load(cls, path: str | Path) -> "PlaceMap":
        path = Path(path)
        if not path.is_file():
            raise MapError(f"{path}: no such map file")
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(bytes(z["meta"]).decode())
                arrays = {k: z[k] for k in z.files if k != "meta"}
        except (OSError, ValueError, KeyError, json.JSONDecodeError) as e:
            raise MapError(f"{path}: not a legnav map ({type(e).__name__}: {e})") from None
        if meta.get("format") != MAP_FORMAT:
            raise MapError(f"{path}: map format {meta.get('format')!r}, this legnav reads {MAP_FORMAT}")
        try:
            pmap = cls(world=meta["world"], cameras=list(meta["cameras"]), coords=arrays["coords"],
                       features=arrays["features"], has_view=arrays["has_view"], edges=arrays["edges"],
                       feature_spec=meta.get("feature_spec", {}), info=meta.get("info", {}),
                       true_poses=arrays.get("true_poses"))
        except KeyError as e:
            raise MapError(f"{path}: map lacks {e}") from None
        P = len(pmap.coords)
        if pmap.coords.shape != (P, 3) or pmap.features.shape[:2] != (P, len(pmap.cameras)) \
                or pmap.has_view.shape != (P, len(pmap.cameras)) or pmap.edges.ndim != 2 or P == 0:
            raise MapError(f"{path}: map arrays disagree in shape (places {P}, cameras {len(pmap.cameras)})")
        return pmap


# -- building ------------------------------------------------------------------------------


LABEL_SOURCES = {"gui": Source.GUI, "idm": Source.IDM, "flow": Source.FLOW, "expert": Source.EXPERT,
                 "teleop": Source.TELEOP, "policy": Source.POLICY}


def parse_label_sources(names: Sequence[str]) -> tuple[Source, ...]:
    out = []
    for n in names:
        if n.lower() not in LABEL_SOURCES:
            raise UsageError(f"--labels: unknown source {n!r} (choose from {', '.join(LABEL_SOURCES)})")
        out.append(LABEL_SOURCES[n.lower()])
    return tuple(out)


def build_place_map(table: Any, *, world: str, labels: Sequence[Source], cameras: Sequence[str] | None = None,
                    features: PixelFeatures | None = None) -> PlaceMap:
    """The map of a StepTable's human-camera steps (see the module docstring)."""
    feats = features or PixelFeatures()
    cams = list(cameras) if cameras else [c for c in table.cameras() if c != "robot"]
    if not cams:
        raise UsageError("the logs hold no human-camera frames to build a map from")
    odo = Odometry.for_world(world)
    steps = table.steps
    # 1. places: identical views on every camera the step has
    key_of: dict[bytes, int] = {}
    place_of = np.full(len(steps), -1, dtype=np.int64)
    first_step: list[int] = []
    for sid, s in enumerate(steps):
        present = [c for c in cams if c in s.rows]
        if not present:
            continue
        key = b"|".join(c.encode() + table.image(sid, c).tobytes() for c in present)
        p = key_of.setdefault(key, len(key_of))
        if p == len(first_step):
            first_step.append(sid)
        place_of[sid] = p
    P = len(first_step)
    if P == 0:
        raise UsageError("the logs hold no steps with human-camera frames")
    # 2. transitions
    raw_edges: list[tuple[int, int, int, float]] = []
    unlabelled = 0
    for ids in table.episode_steps().values():
        for a_id, b_id in zip(ids, ids[1:]):
            p, q = place_of[a_id], place_of[b_id]
            if p < 0 or q < 0:
                continue
            rec = steps[a_id].action(labels)
            if rec is None:
                unlabelled += 1
                continue
            if rec.blocked:
                continue
            raw_edges.append((int(p), int(rec.action), int(q), float(rec.confidence or 1.0)))
    if not raw_edges:
        names = ", ".join(s.name for s in labels)
        raise UsageError(f"no step of the logs has a {names} action: label them first (legnav label ...)")
    # 3. coordinates
    coords, placed, consistent = _place(P, raw_edges, odo)
    keep = np.flatnonzero(placed)
    remap = np.full(P, -1, dtype=np.int64)
    remap[keep] = np.arange(len(keep))
    edges = np.array([(remap[p], a, remap[q], int(ok)) for (p, a, q, _), ok in zip(raw_edges, consistent)
                      if placed[p] and placed[q]], dtype=np.int64).reshape(-1, 4)
    # features of the kept places
    D = feats.dim
    F = np.zeros((len(keep), len(cams), D), np.float32)
    has = np.zeros((len(keep), len(cams)), bool)
    for j, p in enumerate(keep):
        s = steps[first_step[p]]
        for c, cam in enumerate(cams):
            if cam in s.rows:
                has[j, c] = True
    for c, cam in enumerate(cams):
        rows = [j for j in range(len(keep)) if has[j, c]]
        imgs = np.stack([table.image(first_step[keep[j]], cam) for j in rows]) if rows else None
        if imgs is not None:
            F[rows, c] = feats.encode(imgs)
    true = None
    if all(steps[first_step[p]].pose is not None for p in keep):
        true = np.array([steps[first_step[p]].pose for p in keep], dtype=np.float64)
    info = {"steps": int((place_of >= 0).sum()), "places": int(P), "placed": int(len(keep)),
            "transitions": len(raw_edges), "consistent": int(sum(consistent)), "unlabelled": unlabelled,
            "labels": [s.name for s in labels], "episodes": len(table.episode_steps()),
            "logs": len(table.logs)}
    return PlaceMap(world=world, cameras=cams, coords=coords[keep], features=F, has_view=has, edges=edges,
                    feature_spec=feats.spec(), info=info, true_poses=true)


def _place(P: int, edges: list[tuple[int, int, int, float]], odo: Odometry) -> tuple[np.ndarray, np.ndarray, list[bool]]:
    """Coordinates for the largest connected part, trying every root heading."""
    adj: list[list[tuple[int, int, bool, float]]] = [[] for _ in range(P)]
    for p, a, q, w in edges:
        adj[p].append((q, a, True, w))   # forward: q = odo(p, a)
        adj[q].append((p, a, False, w))  # backward: p = odo^-1(q, a)
    degree = np.array([len(n) for n in adj])
    root = int(np.argmax(degree))
    best: tuple[int, np.ndarray, np.ndarray] | None = None
    for h0 in range(odo.n_headings):
        coords, placed = _grow(P, adj, odo, root, h0)
        coords = _relax(adj, odo, coords, placed)
        ok = _consistent(edges, coords, placed, odo)
        score = sum(ok)
        if best is None or score > best[0]:
            best = (score, coords, placed)
    assert best is not None
    _, coords, placed = best
    return coords, placed, _consistent(edges, coords, placed, odo)


def _grow(P: int, adj: list[list[tuple[int, int, bool, float]]], odo: Odometry, root: int,
          h0: int) -> tuple[np.ndarray, np.ndarray]:
    coords = np.zeros((P, 3), dtype=np.int64)
    placed = np.zeros(P, dtype=bool)
    votes: dict[int, dict[tuple[int, int, int], float]] = defaultdict(lambda: defaultdict(float))
    heap: list[tuple[float, int]] = [(-1.0, root)]
    votes[root][(0, 0, h0)] = 1.0
    while heap:
        _, p = heapq.heappop(heap)
        if placed[p]:
            continue
        c, _w = max(votes[p].items(), key=lambda kv: kv[1])
        coords[p] = c
        placed[p] = True
        here = np.array([c])
        for q, a, fwd, w in adj[p]:
            if placed[q]:
                continue
            t = odo.apply(here, a) if fwd else odo.invert(here, a)
            k = (int(t[0, 0]), int(t[0, 1]), int(t[0, 2]))
            votes[q][k] += w
            heapq.heappush(heap, (-max(votes[q].values()), q))
    return coords, placed


def _relax(adj: list[list[tuple[int, int, bool, float]]], odo: Odometry, coords: np.ndarray, placed: np.ndarray,
           rounds: int = 20) -> np.ndarray:
    """Move each place to the pose its neighbours vote for most, until nothing moves:
    the growth placed some places from one (wrong) vote before the others arrived."""
    coords = coords.copy()
    for _ in range(rounds):
        moved = 0
        for p in np.flatnonzero(placed):
            votes: dict[tuple[int, int, int], float] = defaultdict(float)
            for q, a, fwd, w in adj[p]:
                if not placed[q]:
                    continue
                t = odo.invert(coords[q:q + 1], a) if fwd else odo.apply(coords[q:q + 1], a)
                votes[(int(t[0, 0]), int(t[0, 1]), int(t[0, 2]))] += w
            if not votes:
                continue
            best, w_best = max(votes.items(), key=lambda kv: kv[1])
            here = tuple(int(v) for v in coords[p])
            if best != here and w_best > votes.get(here, 0.0):
                coords[p] = best
                moved += 1
        if moved == 0:
            break
    return coords


def _consistent(edges: list[tuple[int, int, int, float]], coords: np.ndarray, placed: np.ndarray,
                odo: Odometry) -> list[bool]:
    if not edges:
        return []
    e = np.array([(p, a, q) for p, a, q, _ in edges], dtype=np.int64)
    ok = placed[e[:, 0]] & placed[e[:, 2]]
    pred = np.empty((len(e), 3), dtype=np.int64)
    for a in Action:
        m = e[:, 1] == int(a)
        if m.any():
            pred[m] = odo.apply(coords[e[m, 0]], a)
    ok &= (pred == coords[e[:, 2]]).all(axis=1)
    return [bool(x) for x in ok]
