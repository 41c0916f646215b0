"""Where the robot is on a place map: a Bayes filter over the map frame's lattice.

A single robot view matched against the map's human views is often one cell or one
turn off (the perspectives differ). The robot also knows what it did, so the belief
is carried through every executed action by the odometry (exact on the lattice),
and each new view only reweights it: evidence from several views adds up, and a
place the view merely resembles is ruled out when the motion does not fit.

States are every (ix, iy, ih) of the map's bounding box plus a margin: poses with a
place of the map carry their views' likelihood; poses without one (never visited by
a demonstration) the caller's score for them (MapPolicy registers the view with their
mapped neighbours' views) or else a flat "unmapped" likelihood, so the robot can be,
and plan, where no human went.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...schemas import Action
from .place_map import PlaceMap


@dataclass
class FilterConfig:
    """Likelihood and prior of the filter (chosen on a validation task seed)."""

    beta: float = 60.0
    """Sharpness: likelihood exp(beta * cosine similarity)."""
    unmapped_quantile: float = 0.99
    """An unmapped pose scores like this quantile of the places' similarities."""
    unmapped_prior: float = 0.3
    """Prior weight of an unmapped pose next to the map (a mapped one weighs 1)."""
    reach_cells: int = 2
    """Unmapped poses further than this from any place start with no belief."""
    blocked_same: float = 0.97
    """Two successive views this similar mean the move did not happen (a wall or a slip): the same
    pose under sensor noise scores above 0.99, a real move below 0.86."""
    register_delta: float = 0.05
    """With neighbour registration (MapPolicy): an unmapped pose scores its best mapped
    neighbour's registration with the view minus this (registration of a true neighbour
    scores a little above a plain match of a near place)."""
    unregistered_drop: float = 0.3
    """With neighbour registration: an unmapped pose no mapped neighbour vouches for
    scores the quantile minus this."""


class MapGrid:
    """The lattice of a map's bounding box: indices, odometry transitions, places."""

    def __init__(self, pmap: PlaceMap, margin: int = 3) -> None:
        self.map = pmap
        self.odo = pmap.odometry
        c = pmap.coords
        self.lo = c[:, :2].min(0) - margin
        hi = c[:, :2].max(0) + margin
        self.nx, self.ny = (hi - self.lo + 1).tolist()
        self.nh = self.odo.n_headings
        self.n = self.nx * self.ny * self.nh
        ix, iy, ih = np.meshgrid(np.arange(self.nx), np.arange(self.ny), np.arange(self.nh), indexing="ij")
        self.poses = np.stack([ix.ravel() + self.lo[0], iy.ravel() + self.lo[1], ih.ravel()], axis=1)
        self.place_state = self.index(c)
        self.mapped = np.zeros(self.n, bool)
        self.mapped[self.place_state] = True
        self.places_unique = int(self.mapped.sum()) == len(self.place_state)
        self.next = np.stack([self._next(a) for a in Action], axis=0)  # (5, n), -1 off the grid

    def index(self, poses: np.ndarray) -> np.ndarray:
        """Grid index of (N, 3) map-frame poses; -1 outside the grid."""
        p = np.asarray(poses, dtype=np.int64).reshape(-1, 3)
        x, y = p[:, 0] - self.lo[0], p[:, 1] - self.lo[1]
        ok = (x >= 0) & (x < self.nx) & (y >= 0) & (y < self.ny)
        out = np.full(len(p), -1, dtype=np.int64)
        out[ok] = (x[ok] * self.ny + y[ok]) * self.nh + p[ok, 2] % self.nh
        return out

    def _next(self, action: Action) -> np.ndarray:
        return self.index(self.odo.apply(self.poses, action))

    def near_map(self, cells: int) -> np.ndarray:
        """Poses within `cells` (Chebyshev, any heading) of a mapped position."""
        occ = np.asarray(self.mapped.reshape(self.nx, self.ny, self.nh).any(axis=2))
        grown = occ.copy()
        for _ in range(cells):
            g = grown.copy()
            g[1:] |= grown[:-1]
            g[:-1] |= grown[1:]
            g[:, 1:] |= grown[:, :-1]
            g[:, :-1] |= grown[:, 1:]
            grown = g
        return np.repeat(grown[:, :, None], self.nh, axis=2).ravel()


class BeliefFilter:
    """The belief over a MapGrid's poses, moved by actions and reweighted by views."""

    def __init__(self, grid: MapGrid, cfg: FilterConfig | None = None) -> None:
        self.grid = grid
        self.cfg = cfg or FilterConfig()
        reach = grid.near_map(self.cfg.reach_cells)
        self.prior = np.where(grid.mapped, 1.0, np.where(reach, self.cfg.unmapped_prior, 0.0))
        self.prior /= self.prior.sum()
        self.belief = self.prior.copy()

    def reset(self) -> None:
        self.belief = self.prior.copy()

    def state_similarity(self, place_sim: np.ndarray, unmapped_sim: np.ndarray | None = None) -> np.ndarray:
        """Per-pose similarity: a mapped pose takes its best place's; an unmapped one its
        similarity from its neighbours (`unmapped_sim`, -inf where none) less the config's
        register_delta if given, else the places' quantile."""
        g = self.grid
        s_un = float(np.quantile(place_sim, self.cfg.unmapped_quantile))
        if unmapped_sim is None:
            out = np.full(g.n, s_un, dtype=np.float64)
        else:
            out = np.where(
                np.isfinite(unmapped_sim), unmapped_sim - self.cfg.register_delta, s_un - self.cfg.unregistered_drop
            ).astype(np.float64)
        out[g.mapped] = -np.inf
        if g.places_unique:
            out[g.place_state] = place_sim
        else:
            np.maximum.at(out, g.place_state, place_sim.astype(np.float64))
        return out

    def observe(self, place_sim: np.ndarray, unmapped_sim: np.ndarray | None = None) -> None:
        """Reweight by a view's similarity to every place (max over the place's cameras)
        and, if given, to every unmapped pose (`state_similarity`)."""
        s = self.state_similarity(place_sim, unmapped_sim)
        like = np.exp(self.cfg.beta * (s - s.max()))
        b = self.belief * like
        total = b.sum()
        self.belief = b / total if total > 0 else self.prior * like / (self.prior * like).sum()

    def move(self, action: Action, *, blocked: bool = False) -> None:
        """Carry the belief through an executed action (a blocked move stays put)."""
        if blocked or action == Action.STAY:
            return
        nxt = self.grid.next[int(action)]
        ok = nxt >= 0
        b = np.zeros_like(self.belief)
        np.add.at(b, nxt[ok], self.belief[ok])
        total = b.sum()
        self.belief = b / total if total > 0 else self.prior.copy()

    def best(self) -> int:
        return int(np.argmax(self.belief))
