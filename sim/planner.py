"""Shortest paths over the five actions: the paper's Dijkstra expert.

Every action costs one step, so Dijkstra's priority queue pops states in
layers of equal distance; we expand a whole layer at once over the lattice's
transition table (numpy), which gives exactly Dijkstra's distances at a
fraction of the cost of a heap — it matters because every sampled task needs a
full distance map. The expert's action at each state is the first of FORWARD,
BACKWARD, LEFT, RIGHT that lowers the distance to the goal, so expert paths are
deterministic.
"""

from __future__ import annotations

import numpy as np

from ..errors import UsageError
from ..schemas import Action
from .lattice import ACTIONS, Lattice, State

UNREACHABLE = -1


class Planner:
    """Distance maps and expert action sequences on one lattice."""

    def __init__(self, lattice: Lattice) -> None:
        self.lattice = lattice
        n = len(lattice)
        moving = ~lattice.blocked[:, :4]  # STAY and blocked moves never shorten a path
        src = np.repeat(np.arange(n), 4).reshape(n, 4)[moving]
        dst = lattice.next[:, :4][moving]
        # Reverse adjacency (CSR): who reaches t in one move.
        order = np.argsort(dst, kind="stable")
        self._rev_src = src[order]
        self._rev_ptr = np.searchsorted(dst[order], np.arange(n + 1))
        self._fwd = np.where(lattice.blocked[:, :4], -1, lattice.next[:, :4])

    def _layers(self, source: int, reverse: bool) -> np.ndarray:
        n = len(self.lattice)
        dist = np.full(n, UNREACHABLE, dtype=np.int64)
        dist[source] = 0
        frontier = np.array([source])
        d = 0
        while len(frontier):
            d += 1
            if reverse:
                starts = self._rev_ptr[frontier]
                lens = self._rev_ptr[frontier + 1] - starts
                offsets = np.repeat(starts - np.cumsum(lens) + lens, lens)
                cand = self._rev_src[offsets + np.arange(int(lens.sum()))]
            else:
                cand = self._fwd[frontier].ravel()
                cand = cand[cand >= 0]
            cand = np.unique(cand)
            cand = cand[dist[cand] == UNREACHABLE]
            dist[cand] = d
            frontier = cand
        return dist

    def distances_from(self, start: int) -> np.ndarray:
        """Steps from `start` to every state (UNREACHABLE = -1)."""
        return self._layers(start, reverse=False)

    def distances_to(self, goal: int) -> np.ndarray:
        """Steps from every state to `goal`."""
        return self._layers(goal, reverse=True)

    def path(self, start: int, goal: int) -> list[Action]:
        """The expert's actions from start to goal (empty if start == goal)."""
        to_goal = self.distances_to(goal)
        if to_goal[start] == UNREACHABLE:
            s, g = self.lattice.states[start], self.lattice.states[goal]
            raise UsageError(f"no path from {s} to {g} in {self.lattice.layout.name}")
        actions: list[Action] = []
        i = start
        while i != goal:
            for k, a in enumerate(ACTIONS[:4]):
                j = self._fwd[i, k]
                if j >= 0 and to_goal[j] == to_goal[i] - 1:
                    actions.append(a)
                    i = int(j)
                    break
            else:  # cannot happen on a consistent distance map
                raise RuntimeError(f"planner: no descending move at {self.lattice.states[i]}")
        return actions

    def sample_task(self, rng: np.random.Generator, distance: int, *, attempts: int = 200) -> tuple[State, State]:
        """A uniformly random start and a random goal exactly `distance` steps from it."""
        if distance < 0:
            raise UsageError(f"a task distance must be >= 0 steps, got {distance}")
        n = len(self.lattice)
        longest = 0
        for _ in range(attempts):
            start = int(rng.integers(n))
            dist = self.distances_from(start)
            longest = max(longest, int(dist.max()))
            goals = np.flatnonzero(dist == distance)
            if len(goals):
                goal = int(goals[rng.integers(len(goals))])
                return self.lattice.states[start], self.lattice.states[goal]
        raise UsageError(  # worded for any caller: sim demos' --steps, eval's --distance
            f"no start and goal {distance} steps apart in {self.lattice.layout.name} "
            f"(the longest shortest path from {attempts} random starts is {longest} steps)"
        )
