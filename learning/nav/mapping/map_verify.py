"""Bridges checked by views: the map's dead ends re-placed where their pictures fit.

A map's poses come from labelled transitions, outvoted where paths cross (map_build.py). But
a transition that is a *bridge* of the place graph (removing it cuts off a part, often a
dead-end stretch that one demonstration walked alone) has no other path to outvote it: one
wrong label there places the whole part wrongly. In OfficeWorld a 90 deg turn of a 75 deg
view shares no picture, so the IDM mistakes LEFT for RIGHT there, and the stretch after it
lands facing backwards (25 of the 34 wrong places of a 500-demonstration map).

With depth (view_model.py), the pictures decide: for each bridge, outermost first, the part
it cuts off is placed as each of the four moves would put it, and each placement is scored
by how well its places' own pictures match the views rendered at their new poses from the
places outside it. The move whose placement fits best replaces the label when it fits
clearly better.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from ....progress import progress_bar
from ..goal_match import masked_ncc
from ..odometry import MOVES, Odometry
from ..view_model import MIN_COVERAGE, CameraModel, ViewModel


@dataclass
class VerifyConfig:
    """How a bridge's placements are scored (chosen on map accuracy, validation maps)."""

    places: int = 10
    """The cut-off part's places nearest the bridge that are rendered per placement."""
    radius_cells: int = 2
    """Sources: the outside places at the same heading within this many cells, ..."""
    radius_places: int = 4
    """... the nearest this many, and those one move away."""
    floor: float = 0.4
    """A rendered place counts (similarity - floor): above it for the placement, below against."""
    margin: float = 0.3
    """A placement replaces the label's when it scores this much more (and above 0: when every
    placement fits badly, the part is somewhere the outside places do not show)."""
    max_part: int = 400
    """Parts larger than this are left as the votes placed them."""


def bridges(n: int, edges: np.ndarray) -> list[int]:
    """One row of `edges` ((E, >=3): from, action, to) per bridge of the graph of n places
    linked where a transition joins them, however many (Tarjan's low-link, iterative): a
    stretch walked there and back by one person hangs on its labels as much as one walked once."""
    adj = _adjacency(n, edges)
    disc = np.full(n, -1)
    low = np.zeros(n, np.int64)
    out: list[int] = []
    t = 0
    for s in range(n):
        if disc[s] >= 0:
            continue
        disc[s] = low[s] = t
        t += 1
        stack = [(s, -1, -1, iter(adj[s]))]
        while stack:
            u, up, via, it = stack[-1]
            step = next(it, None)
            if step is None:
                stack.pop()
                if stack:
                    parent = stack[-1][0]
                    low[parent] = min(low[parent], low[u])
                    if low[u] > disc[parent]:
                        out.append(via)
                continue
            v, k = step
            if v == up:
                continue
            if disc[v] < 0:
                disc[v] = low[v] = t
                t += 1
                stack.append((v, u, k, iter(adj[v])))
            else:
                low[u] = min(low[u], disc[v])
    return out


def _adjacency(n: int, edges: np.ndarray) -> list[list[tuple[int, int]]]:
    """Per place, (neighbour, edge row) for every transition that joins it to another place."""
    adj: list[list[tuple[int, int]]] = [[] for _ in range(n)]
    for k, (p, q) in enumerate(edges[:, [0, 2]].tolist()):
        if p != q:
            adj[p].append((q, k))
            adj[q].append((p, k))
    return adj


class BridgeVerifier:
    """Re-places the parts of a map that hang on one transition, by their views."""

    def __init__(
        self,
        coords: np.ndarray,
        edges: np.ndarray,
        depth: np.ndarray,
        colour: np.ndarray,
        camera: CameraModel,
        features: np.ndarray,
        odometry: Odometry,
        cfg: VerifyConfig | None = None,
    ) -> None:
        """`edges` (E, 4): from, action, to, consistent; `depth`, `colour` and `camera`: the
        places' view model (view_model.py); `features` (P, D): each place's reference-camera
        feature (zero rows: none)."""
        self.coords = np.array(coords, np.int64, copy=True)
        self.edges = np.asarray(edges, np.int64)
        self.vm = ViewModel(self.coords, depth, colour, camera, odometry)  # renders follow the parts as they move
        self.F, self.odo = features, odometry
        self.cfg = cfg or VerifyConfig()
        self.size = int(round(np.sqrt(features.shape[1] / 3)))
        self.n = len(self.coords)
        self.adj = _adjacency(self.n, self.edges)
        self.has_depth = depth[:, 0] > 0
        self._at = {tuple(c): i for i, c in enumerate(self.coords.tolist())}  # pose -> place
        self.changed: list[tuple[int, int, int]] = []
        """(edge row, label's move, chosen move) per bridge whose part moved."""
        self.places_moved = 0
        self.checked = 0
        self._scores: dict[tuple[int, ...], float | None] = {}
        """A place's score at a pose from some sources, by the sources' poses too (None: too little covered)."""

    def run(self) -> np.ndarray:
        """The corrected coordinates: each bridge checked, the core's side first."""
        cut = {self._link(k): k for k in bridges(self.n, self.edges)}
        order = self._outermost_first(cut)
        for k in progress_bar(order, desc="bridges", unit="bridge", leave=False, disable=len(order) < 200):
            self._check(k)
        return self.coords

    def _link(self, k: int) -> tuple[int, int]:
        p, q = int(self.edges[k, 0]), int(self.edges[k, 2])
        return (p, q) if p < q else (q, p)

    def _outermost_first(self, cut: dict[tuple[int, int], int]) -> list[int]:
        """Bridges in breadth-first order from the largest bridge-free part."""
        comp = np.full(self.n, -1)
        sizes: list[int] = []
        for s in range(self.n):
            if comp[s] >= 0:
                continue
            c = len(sizes)
            comp[s], queue, size = c, deque([s]), 0
            while queue:
                u = queue.popleft()
                size += 1
                for v, k in self.adj[u]:
                    if self._link(k) not in cut and comp[v] < 0:
                        comp[v] = c
                        queue.append(v)
            sizes.append(size)
        members: list[list[int]] = [[] for _ in sizes]
        for u, c in enumerate(comp.tolist()):
            members[c].append(u)
        root = int(np.argmax(sizes))
        seen_comp = {root}
        order: list[int] = []
        queue = deque(members[root])
        while queue:
            u = queue.popleft()
            for v, k in self.adj[u]:
                if self._link(k) in cut and comp[v] not in seen_comp:
                    seen_comp.add(int(comp[v]))
                    order.append(cut[self._link(k)])
                    queue.extend(members[comp[v]])
        return order

    def _part(self, inside: int, k: int) -> list[int]:
        """The places reached from `inside` without crossing the link of edge k, nearest first."""
        link = {int(self.edges[k, 0]), int(self.edges[k, 2])}
        seen = {inside}
        order = [inside]
        queue = deque([inside])
        while queue and len(order) <= self.cfg.max_part:
            u = queue.popleft()
            for v, j in self.adj[u]:
                if v not in seen and not (u in link and v in link):
                    seen.add(v)
                    order.append(v)
                    queue.append(v)
        return order

    def _check(self, k: int) -> None:
        p, a, q = (int(x) for x in self.edges[k, :3])
        part_p, part_q = self._part(p, k), self._part(q, k)  # each capped at max_part + 1
        outer, forward = (p, True) if len(part_p) > len(part_q) else (q, False)
        part = part_q if forward else part_p
        if len(part) > self.cfg.max_part:
            return
        base = self.coords[outer][None]
        placements = {}
        for m in MOVES:
            at = (self.odo.apply(base, m) if forward else self.odo.invert(base, m))[0]
            placements[int(m)] = self._grow(part, at)
        scores = {m: self._score(poses, part) for m, poses in placements.items()}
        self.checked += 1
        best = max(scores, key=lambda m: scores[m])
        if best != a and scores[best] > 0 and scores[best] >= scores[a] + self.cfg.margin:
            self._move(part, placements[best])
            self.changed.append((k, a, best))

    def _move(self, part: list[int], poses: np.ndarray) -> None:
        self.places_moved += int((self.coords[part] != poses).any(axis=1).sum())
        for i, old in zip(part, self.coords[part].tolist()):
            if self._at.get(tuple(old)) == i:
                del self._at[tuple(old)]
        self.coords[part] = poses
        self._at.update({tuple(c): i for i, c in zip(part, poses.tolist())})

    def _grow(self, part: list[int], at: np.ndarray) -> np.ndarray:
        """The part's poses with its first place at `at`, dead-reckoned through its own
        consistent edges (odometry depends on the absolute heading, so this is no rigid move)."""
        idx = {p: i for i, p in enumerate(part)}
        out = np.zeros((len(part), 3), np.int64)
        done = np.zeros(len(part), bool)
        out[0] = at
        done[0] = True
        queue = deque([part[0]])
        while queue:
            u = queue.popleft()
            here = out[idx[u]][None]
            for v, j in self.adj[u]:
                i = idx.get(v)
                if i is None or done[i]:
                    continue
                pp, a, _, ok = (int(x) for x in self.edges[j])
                if not ok:
                    continue
                out[i] = (self.odo.apply(here, a) if pp == u else self.odo.invert(here, a))[0]
                done[i] = True
                queue.append(v)
        # places reached only through edges the votes overruled keep their offset to the first
        rest = ~done
        if rest.any():
            out[rest] = self.coords[np.array(part)[rest]] - self.coords[part[0]] + at
            out[rest, 2] %= self.odo.n_headings
        return out

    def _score(self, poses: np.ndarray, part: list[int]) -> float:
        """Sum over the part's nearest places of (rendered similarity - floor): the normalised
        cross-correlation over the pixels the render covers."""
        cfg = self.cfg
        inside = set(part)
        total = 0.0
        for pose, place in zip(poses[: cfg.places], part[: cfg.places]):
            if not self.F[place].any():
                continue
            srcs = self._sources(pose, inside)
            if not srcs:
                continue
            # the neighbouring bridges' placements put the same places at the same poses, beside
            # the same sources, again: a score is kept while its sources stay where they were
            key = (place, *pose.tolist(), *srcs, *self.coords[srcs].ravel().tolist())
            if key not in self._scores:
                self._scores[key] = self._rendered_score(place, pose, srcs)
            score = self._scores[key]
            if score is not None:
                total += score
        return total

    def _rendered_score(self, place: int, pose: np.ndarray, srcs: list[int]) -> float | None:
        """The place's picture against the view rendered at `pose` from `srcs`, less the floor;
        None where the render covers too little to compare."""
        img, mask = self.vm.render(pose, self.vm.cloud(srcs), self.vm.reference, self.size)
        if mask.mean() < MIN_COVERAGE:
            return None
        view = self.F[place].reshape(1, self.size, self.size, 3)
        return float(masked_ncc(img, mask, view)[0]) - self.cfg.floor

    def _sources(self, pose: np.ndarray, inside: set[int]) -> list[int]:
        """Outside places with depth at the pose's heading near it, and one move away."""
        key = self._at
        R = self.cfg.radius_cells
        near = []
        for dx in range(-R, R + 1):
            for dy in range(-R, R + 1):
                if dx * dx + dy * dy <= R * R:
                    q = key.get((int(pose[0]) + dx, int(pose[1]) + dy, int(pose[2])))
                    if q is not None and q not in inside:
                        near.append((dx * dx + dy * dy, q))
        out = [q for _, q in sorted(near)[: self.cfg.radius_places]]
        for nb in self.odo.neighbours(*(int(v) for v in pose)):  # one move away
            q = key.get(nb)
            if q is not None and q not in inside and q not in out:
                out.append(q)
        return [q for q in out if self.has_depth[q]]
