"""Places by appearance: demonstrations aligned through views that look alike, by consensus.

In the exact sim a person who passes the same state twice sees the same bytes, so places
merge on identical views (map_build._places). A real person never stands at the same pose
twice: the views of one lattice state differ by noise, light, a few centimetres and a few
degrees, and a view taken a cell to the side can look more alike than the same cell's (a
3 deg turn shifts the picture as much as a 10 cm side step does at 2 m). So no single pair of
views can say "same place" reliably; many pairs together can.

1. **Segments.** Each demonstration is cut at its doubtful labels into segments whose steps
   are placed relative to each other by the odometry of their labels (a rigid chain).
2. **Links.** Every place's most similar views among the other demonstrations' places
   (mean cosine over the rig's cameras of blurred, mean-centred small pixels). A link says
   "these two were taken at about the same pose".
3. **Consensus.** A link from a placed place to step k of an unplaced segment votes, through
   the segment's labels, for the pose of the segment's first step. The segment with the
   strongest agreeing votes is placed next, at its vote's mode: a wrong link (a neighbouring
   cell, a look-alike) scatters its vote while the right ones pile up on one pose.
4. **Places.** Steps placed at the same pose become one place.

Nothing reads a pose from the logs: the links are pictures, the chain is labels.
"""

from __future__ import annotations

import heapq
from collections import defaultdict
from dataclasses import dataclass

import cv2
import numpy as np

from ....schemas import Action
from ..odometry import Odometry

Pose = tuple[int, int, int]


@dataclass
class LinkConfig:
    """How places are linked and placed by appearance."""

    size: int = 16
    """Link features: the views at this many pixels a side (area-averaged: shift-tolerant)."""
    neighbours: int = 2
    """Links per place: its most similar places of other demonstrations."""
    min_similarity: float = 0.8
    """A link's mean cosine over the cameras, at least."""
    mutual: bool = False
    """Keep a link only where each place is among the other's most similar (a look-alike that many
    places resemble links to none of them)."""
    split_confidence: float = 0.9
    """A label less probable than this cuts its demonstration into two segments."""
    min_votes: float = 2.0
    """Votes a segment's mode needs before the segment is placed (one link is 1)."""
    refine_rounds: int = 5
    """Rounds of re-placing every segment at the mode of all its links' votes."""


@dataclass
class Segment:
    places: list[int]
    actions: list[int]
    """actions[k] leads from places[k] to places[k + 1]."""


def link_features(images: dict[str, np.ndarray], size: int) -> np.ndarray:
    """(P, C * size * size * 3) unit vectors: each camera's view area-averaged to `size`, each
    channel mean-centred, each camera unit length, scaled so a dot product is the cameras' mean
    cosine. `images`: camera -> (P, H, W, 3) uint8 (zeros where a place lacks that camera)."""
    cams = sorted(images)
    out = []
    for c in cams:
        imgs = images[c]
        small = np.stack([cv2.resize(im, (size, size), interpolation=cv2.INTER_AREA) for im in imgs])
        px = small.astype(np.float32).reshape(len(small), -1, 3)
        px -= px.mean(axis=1, keepdims=True)
        x = px.reshape(len(px), -1)
        x /= np.linalg.norm(x, axis=1, keepdims=True) + 1e-6
        out.append(x / np.sqrt(len(cams)))
    return np.concatenate(out, axis=1)


def appearance_links(
    feats: np.ndarray, episode: np.ndarray, cfg: LinkConfig, chunk: int = 1024
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a, b, similarity): each place a's `neighbours` most similar places b of other episodes,
    at least `min_similarity` alike."""
    P = len(feats)
    A, B, S = [], [], []
    k = min(cfg.neighbours, max(P - 1, 1))
    for s in range(0, P, chunk):
        sim = feats[s : s + chunk] @ feats.T
        sim[episode[s : s + chunk, None] == episode[None, :]] = -np.inf
        top = np.argpartition(-sim, k - 1, axis=1)[:, :k] if P > k else np.argsort(-sim, axis=1)[:, :k]
        rows = np.repeat(np.arange(s, s + len(sim)), top.shape[1])
        cols = top.ravel()
        vals = sim[rows - s, cols]
        keep = vals >= cfg.min_similarity
        A.append(rows[keep])
        B.append(cols[keep])
        S.append(vals[keep])
    if not A:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    a, b, sim = np.concatenate(A), np.concatenate(B), np.concatenate(S)
    if cfg.mutual:
        pairs = set(zip(a.tolist(), b.tolist()))
        both = np.array([(y, x) in pairs for x, y in zip(a.tolist(), b.tolist())], bool)
        keep = both & (a < b)  # each mutual pair once
        a, b, sim = a[keep], b[keep], sim[keep]
    return a, b, sim


def segments(chains: list[tuple[list[int], list[int], list[float]]], cfg: LinkConfig) -> list[Segment]:
    """Each chain (places, actions between them (-1: none), label confidences) cut where a label
    is missing or doubtful."""
    out: list[Segment] = []
    for places, actions, conf in chains:
        cur = Segment([places[0]], [])
        for k, (a, p) in enumerate(zip(actions, conf)):
            if a < 0 or p < cfg.split_confidence:
                out.append(cur)
                cur = Segment([places[k + 1]], [])
            else:
                cur.places.append(places[k + 1])
                cur.actions.append(a)
        out.append(cur)
    return out


class _Chains:
    """Each segment's steps relative to its first, for each heading the first could have: the
    odometry depends on the absolute heading (a lattice's diagonals), so a chain's shape does too."""

    def __init__(self, segs: list[Segment], odo: Odometry) -> None:
        n = odo.n_headings
        disp = odo.displacement
        self.turns: list[np.ndarray] = []  # (K + 1,) heading of step k relative to the first
        self.xy: list[np.ndarray] = []  # (n, K + 1, 2) cells from the first, per first heading
        for seg in segs:
            r = [0]
            sign = []
            for a in seg.actions:
                act = Action(a)
                sign.append(1 if act == Action.FORWARD else -1 if act == Action.BACKWARD else 0)
                r.append(r[-1] + (1 if act == Action.LEFT else -1 if act == Action.RIGHT else 0))
            rel = np.array(r, np.int64)
            h = (np.arange(n)[:, None] + rel[None, :-1]) % n  # (n, K) heading before each move
            moves = disp[h] * np.array(sign, np.int64).reshape(1, -1, 1)  # (n, K, 2)
            xy = np.concatenate([np.zeros((n, 1, 2), np.int64), np.cumsum(moves, axis=1)], axis=1)
            self.turns.append(rel)
            self.xy.append(xy)
        self.n = n

    def poses(self, j: int, start: Pose) -> np.ndarray:
        """(K + 1, 3) poses of segment j's steps when its first is at `start`."""
        h0 = start[2] % self.n
        xy = self.xy[j][h0] + np.array(start[:2], np.int64)
        return np.concatenate([xy, ((h0 + self.turns[j]) % self.n)[:, None]], axis=1)

    def start_from(self, j: int, k: int, pose: np.ndarray) -> Pose:
        """The pose of segment j's first step if its step k is at `pose`."""
        h0 = int((pose[2] - self.turns[j][k]) % self.n)
        xy = pose[:2] - self.xy[j][h0, k]
        return int(xy[0]), int(xy[1]), h0


def _mode(votes: dict[Pose, float]) -> tuple[Pose, float]:
    """The vote's mode, each pose scored with half of its four same-heading neighbours' votes
    (a link one cell off still says roughly where)."""
    best, score = next(iter(votes)), -1.0
    for p, v in votes.items():
        x, y, h = p
        sc = v + 0.5 * sum(votes.get(q, 0.0) for q in ((x + 1, y, h), (x - 1, y, h), (x, y + 1, h), (x, y - 1, h)))
        if sc > score:
            best, score = p, sc
    return best, score


def align(
    P: int,
    segs: list[Segment],
    links: tuple[np.ndarray, np.ndarray, np.ndarray],
    odo: Odometry,
    cfg: LinkConfig,
    root_heading: int,
) -> tuple[np.ndarray, np.ndarray, float]:
    """(coords (P, 3), placed (P,), agreement) of every place: segments placed by consensus from
    the best-linked one, which starts at (0, 0, root_heading), then each re-placed at the mode of
    the votes of all its links (`refine_rounds` times), so an early misplacement does not carry
    into every segment placed after it."""
    a, b, _s = links
    chains = _Chains(segs, odo)
    member: dict[int, list[tuple[int, int]]] = defaultdict(list)  # place -> (segment, position)
    for j, seg in enumerate(segs):
        for k, q in enumerate(seg.places):
            member[q].append((j, k))
    nbr: dict[int, list[int]] = defaultdict(list)  # place -> linked places
    for x, y in zip(a.tolist(), b.tolist()):
        nbr[x].append(y)
        nbr[y].append(x)
    coords = np.zeros((P, 3), np.int64)
    placed = np.zeros(P, bool)
    done = np.zeros(len(segs), bool)
    if not segs:
        return coords, placed, 0.0
    votes: list[dict[Pose, float]] = [defaultdict(float) for _ in segs]
    heap: list[tuple[float, int]] = []

    def vote(j: int, k: int, pose: np.ndarray, w: float) -> None:
        start = chains.start_from(j, k, pose)
        votes[j][start] += w
        heapq.heappush(heap, (-votes[j][start], j))

    def place(j: int, start: Pose) -> None:
        done[j] = True
        for q, pose in zip(segs[j].places, chains.poses(j, start)):
            if placed[q]:
                continue
            coords[q] = pose
            placed[q] = True
            for j2, k2 in member[q]:  # the same place in another segment: a sure vote
                if not done[j2]:
                    vote(j2, k2, pose, 10.0)
            for r in nbr[q]:
                for j2, k2 in member[r]:
                    if not done[j2]:
                        vote(j2, k2, pose, 1.0)

    degree = [sum(len(nbr[q]) for q in seg.places) for seg in segs]
    place(int(np.argmax(degree)), (0, 0, root_heading))
    while heap:
        neg, j = heapq.heappop(heap)
        if done[j]:
            continue
        if max(votes[j].values()) + 1e-9 < -neg:  # a stale entry: a fresher one is in the heap
            continue
        start, score = _mode(votes[j])
        if votes[j][start] < cfg.min_votes and score < cfg.min_votes:
            continue
        place(j, start)
    only = {q for q, m in member.items() if len(m) == 1}  # places of one segment can move with it
    for _ in range(cfg.refine_rounds):
        moved = 0
        for j in np.flatnonzero(done).tolist():
            v: dict[Pose, float] = defaultdict(float)
            for k, q in enumerate(segs[j].places):
                for r in nbr[q]:
                    if placed[r] and member[r][0][0] != j:
                        v[chains.start_from(j, k, coords[r])] += 1.0
            if not v or not all(q in only for q in segs[j].places):
                continue
            start, _ = _mode(v)
            new = chains.poses(j, start)
            if not (coords[segs[j].places] == new).all():
                coords[segs[j].places] = new
                moved += 1
        if moved == 0:
            break
    return coords, placed, agreement(coords, placed, links, segs, chains, done)


def agreement(
    coords: np.ndarray,
    placed: np.ndarray,
    links: tuple[np.ndarray, np.ndarray, np.ndarray],
    segs: list[Segment],
    chains: _Chains,
    done: np.ndarray,
) -> float:
    """How well a placement fits its evidence: links whose two places landed within a cell at one
    heading, plus ten for every place a second segment passes through where that segment's chain
    puts it (a root heading the odometry does not fit distorts the chains and loses both)."""
    a, b, _ = links
    ok = placed[a] & placed[b]
    d = np.abs(coords[a] - coords[b])
    near = ok & (d[:, 2] == 0) & (d[:, :2].max(axis=1) <= 1)
    score = float(near.sum())
    seen: dict[int, int] = {}
    for j in np.flatnonzero(done):
        for q in segs[j].places:
            seen[q] = seen.get(q, 0) + 1
    shared = {q for q, c in seen.items() if c > 1}
    if shared:
        for j in np.flatnonzero(done):
            qs = [q for q in segs[j].places if q in shared]
            if not qs:
                continue
            k = segs[j].places.index(qs[0])
            poses = chains.poses(int(j), chains.start_from(int(j), k, coords[qs[0]]))
            score += 10.0 * sum(bool((poses[segs[j].places.index(q)] == coords[q]).all()) for q in qs[1:])
    return score


def link_score(coords: np.ndarray, placed: np.ndarray, links: tuple[np.ndarray, np.ndarray, np.ndarray]) -> int:
    """Links whose two places landed on the same pose."""
    a, b, _ = links
    ok = placed[a] & placed[b]
    return int((ok & (coords[a] == coords[b]).all(axis=1)).sum())
