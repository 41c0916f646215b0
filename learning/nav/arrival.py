"""Where the goal photo was taken, where the robot is beside it, and when to stop: continuous poses
from registration against the map's keyframes.

The map's lattice places the goal photo and the robot no finer than a cell (0.1 m, 30 deg in
NavWorld), and under real pictures often a cell or a turn off. The last metre is decided here
instead, teach-and-repeat style: the goal photo and the robot's view are both registered
(registration.py) against the *same* keyframes, the places with depth nearest the goal. Each
registration is a pose relative to where that keyframe's picture was really taken, so the
robot's offset from the goal, `relative(robot, goal)`, does not depend on where the map put the
keyframe: the map's own errors cancel.

* `GoalFix.set_goal` (once per goal): the goal photo registered against up to `keyframes` places near
  the goal hypotheses, under the human camera model the keyframes fit best together, the largest group
  that agrees in the map frame kept.
* `GoalFix.offsets` and `GoalFix.decide` (every step): the robot's view registered against those
  keyframes (or, facing elsewhere, the place nearest a guess); the offset another fit agrees with.
* `approach_move`: stop inside the stop radius and heading (inside the protocol's one step and half a
  turn, for the registration's own error), else the first move of the shortest lattice-move sequence
  that gets there.

It reads only the map, the goal image and the robot's views.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from .odometry import Odometry
from .place_map import PlaceMap
from .registration import Keyframe, Registration, RegistrationConfig, compose, register, relative
from .view_model import CameraModel


@dataclass(frozen=True)
class ApproachConfig:
    """The continuous last metre: keyframes, acceptance, stop and servo (chosen on a validation seed)."""

    keyframes: int = 3
    """Keyframes the goal photo is registered against (places with depth nearest the goal hypotheses)."""
    keyframe_radius_cells: int = 3
    """... within this many cells of a hypothesis, at its heading or one turn either side."""
    robot_keyframes: int = 2
    """Of those, the best-fitting this many are the robot's keyframes where it faces the goal's way."""
    registrations: int = 4
    """Registrations of the robot's view per step at most (~30 ms each on one core)."""
    facing_deg: float = 50.0
    """A guess faces the goal's way within 1.5 turns and this angle (two thirds of a 75 deg view: a view
    turned further shares too little of the goal keyframe's picture to register against it)."""
    near_cells: float = 4.0
    """The belief's best pose is a guess for the robot's registration while it is this close to the goal."""
    max_cost: float = 0.004
    """A registration fitting worse than this (robust mean residual) is no evidence."""
    min_coverage: float = 0.3
    """... nor one whose view holds less than this share of the keyframe's points."""
    stop_radius_m: float = 0.15
    """Stop when the registered goal is this close (the protocol's radius is one step, 0.2 m)."""
    stop_turn_frac: float = 0.85
    """... and its heading within this share of half a turn, by a fit against a goal keyframe that another
    fit agrees with (`GoalOffset.support`)."""
    carry_steps: int = 2
    """Steps the last accepted offset is carried through the moves without a new fit, to move by."""
    plan_moves: int = 4
    """The last metre's plan: the shortest sequence of up to this many lattice moves that brings the
    registered goal inside the stop radius and heading (breadth first); longer: the map's plan."""
    agree_m: float = 0.08
    """Two offsets of the goal this close agree (plus `agree_frac` of its distance, and within 0.3 rad)."""
    agree_frac: float = 0.25
    alone_score: float = 0.0015
    """A single fit with nothing to check it against is taken at this score (cost over coverage) or better."""
    robot_cost_ratio: float = 2.5
    """The robot's fit to a keyframe this many times worse than the goal photo's is no evidence."""
    min_ref_cost: float = 0.001
    """... where the goal photo's own fit is better than this, this instead."""
    regions: int = 1
    """Goal hypotheses far apart (look-alike places) whose keyframes the goal photo is registered against;
    the region that fits best wins."""
    goal_from_keyframe: bool = False
    """Also start the goal photo's registration from each keyframe's own pose (twice the time)."""
    goal_cost_ratio: float = 1.8
    """A keyframe the goal photo fits this many times worse than the best one is left out."""
    map_agree_m: float = 0.2
    """Keyframes that place the goal photo this close in the map frame (and within half a turn) agree."""
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)


@dataclass(frozen=True)
class GoalOffset:
    """The goal in the robot's frame (x ahead, y left, yaw), from one keyframe."""

    x_m: float
    y_m: float
    yaw_rad: float
    keyframe: int
    cost: float
    support: int = 0
    """How many other fits (another keyframe, the last step's offset carried through the move) agree."""
    direct: bool = True
    """Against a keyframe the goal photo was registered against too (the map's error cancels); else through
    the map frame, from a keyframe elsewhere: good enough to move by, never to stop on."""
    yaw_map: float = 0.0
    """The robot's heading in the map frame: which lattice move a FORWARD is (the controller snaps each step
    to the cell grid, so off the axes a step is not straight ahead)."""

    @property
    def distance_m(self) -> float:
        return math.hypot(self.x_m, self.y_m)


class GoalFix:
    """The goal photo placed against keyframes near the goal; the robot placed against the same ones."""

    def __init__(self, pmap: PlaceMap, cfg: ApproachConfig | None = None) -> None:
        if pmap.depth is None or pmap.colour is None:
            raise ValueError("GoalFix needs a map with depth (view model)")
        self.map, self.cfg = pmap, cfg or ApproachConfig()
        self.odo = odo = pmap.odometry
        self.cell_m, self.turn_deg, self.nh = odo.cell_m, odo.turn_deg, odo.n_headings
        models = pmap.info.get("camera_models") or {}
        self.reference = CameraModel(*models[pmap.info["view_reference"]])
        self.human_cameras = [CameraModel(*models[c]) for c in pmap.cameras if c in models]
        self.has_depth = np.flatnonzero((pmap.depth > 0).mean(axis=1) > 0.3)
        """Places whose depth covers enough of their picture to be keyframes."""
        self._keyframes: dict[int, Keyframe] = {}
        self.goal: list[tuple[int, Registration]] = []
        """(place, the goal photo's registration against it), best fit first."""

    def keyframe(self, place: int) -> Keyframe:
        kf = self._keyframes.get(place)
        if kf is None:
            S = int(round(math.sqrt(self.map.depth.shape[1])))  # type: ignore[union-attr]
            kf = Keyframe(
                self.map.colour[place].reshape(S, S, 3),  # type: ignore[index]
                self.map.depth[place].astype(np.float32),  # type: ignore[index]
                self.reference,
                self.cfg.registration,
            )
            self._keyframes[place] = kf
        return kf

    def metric(self, pose: np.ndarray) -> tuple[float, float, float]:
        return self.odo.metric(pose)

    def candidates(self, hypotheses: list[np.ndarray]) -> list[int]:
        """Places with depth near the goal hypotheses (lattice poses, best first): nearest first, at the
        hypothesis' heading before those a turn off."""
        coords = self.map.coords[self.has_depth]
        found: dict[int, float] = {}
        for rank, h in enumerate(hypotheses):
            d = np.hypot(coords[:, 0] - h[0], coords[:, 1] - h[1])
            dh = np.abs(((coords[:, 2] - h[2]) + self.nh // 2) % self.nh - self.nh // 2)
            ok = (d <= self.cfg.keyframe_radius_cells) & (dh <= 1)
            for j in np.flatnonzero(ok):
                score = rank * 10.0 + d[j] + 2.0 * dh[j]
                p = int(self.has_depth[j])
                found[p] = min(found.get(p, math.inf), score)
        return sorted(found, key=lambda p: found[p])

    def set_goal(self, goal_rgb: np.ndarray, hypotheses: list[np.ndarray]) -> None:
        """Register the goal photo against the keyframes near `hypotheses` (map-frame lattice poses, best
        first), and keep the largest group of keyframes that place it alike in the map frame: a keyframe
        that puts the goal elsewhere is fitting a look-alike. With `regions` above 1, the same near each of
        that many hypotheses far apart (a look-alike place elsewhere), and the region that fits best wins."""
        cfg = self.cfg
        regions: list[np.ndarray] = []
        for h in hypotheses:
            if len(regions) < cfg.regions and all(
                math.hypot(float(h[0] - r[0]), float(h[1] - r[1])) > 2 * cfg.keyframe_radius_cells for r in regions
            ):
                regions.append(h)
        best: list[tuple[int, Registration]] = []
        best_score = math.inf
        for h in regions:
            # one region: keyframes near every hypothesis, the best's first (near only its own otherwise)
            kept = self._fit_region(goal_rgb, h, hypotheses if cfg.regions == 1 else [h])
            if not kept:
                continue
            score = float(np.median([r.cost / max(r.coverage, 1e-3) for _, r in kept]))
            if score < best_score:
                best, best_score = kept, score
        self.goal = best

    def _fit_region(
        self, goal_rgb: np.ndarray, hypothesis: np.ndarray, around: list[np.ndarray]
    ) -> list[tuple[int, Registration]]:
        """The goal photo against the keyframes near the poses `around` (started from `hypothesis`): the
        largest agreeing group, best first."""
        cfg = self.cfg
        per_camera: list[dict[int, Registration]] = [{} for _ in self.human_cameras]
        places = [p for p in self.candidates(around)[: cfg.keyframes]]
        for place in places:
            kf_pose = self.metric(self.map.coords[place])
            # from the goal hypothesis and, where asked, from the keyframe's own pose (a person stood there)
            starts = [relative(kf_pose, self.metric(hypothesis))] + (
                [(0.0, 0.0, 0.0)] if cfg.goal_from_keyframe else []
            )
            for c, cam in enumerate(self.human_cameras):
                for guess in starts:
                    r = register(self.keyframe(place), goal_rgb, cam, guess=guess, cfg=cfg.registration)
                    if (
                        r is not None
                        and self._accept(r)
                        and (place not in per_camera[c] or r.cost < per_camera[c][place].cost)
                    ):
                        per_camera[c][place] = r

        # one camera took the photo: the one the keyframes fit best together (a wrong height fits some alike)
        def total(fits: dict[int, Registration]) -> tuple[int, float]:
            return (-len(fits), float(np.median([r.cost for r in fits.values()])) if fits else math.inf)

        chosen = min(per_camera, key=total) if per_camera else {}
        fits = [(p, chosen[p]) for p in places if p in chosen]
        in_map = [compose(self.metric(self.map.coords[p]), r.pose) for p, r in fits]
        half = math.radians(self.turn_deg) / 2

        def near(a: tuple[float, float, float], b: tuple[float, float, float]) -> bool:
            return (
                math.hypot(a[0] - b[0], a[1] - b[1]) < cfg.map_agree_m
                and abs(math.remainder(a[2] - b[2], 2 * math.pi)) < half
            )

        groups = [[j for j in range(len(fits)) if near(in_map[i], in_map[j])] for i in range(len(fits))]
        # the largest group; among equals, the one with the best fit in it
        group = max(groups, key=lambda g: (len(g), -min(fits[j][1].cost for j in g)), default=[])
        kept = [fits[j] for j in group]
        floor = min((r.cost for _, r in kept), default=0.0)
        kept = [(p, r) for p, r in kept if r.cost <= cfg.goal_cost_ratio * floor]
        return sorted(kept, key=lambda t: t[1].cost / max(t[1].coverage, 1e-3))

    def _accept(self, r: Registration) -> bool:
        return r.cost <= self.cfg.max_cost and r.coverage >= self.cfg.min_coverage

    def goal_pose(self) -> tuple[float, float, float] | None:
        """The goal photo's pose in the map frame by its best keyframe (its lattice pose; for planning)."""
        if not self.goal:
            return None
        place, r = self.goal[0]
        return compose(self.metric(self.map.coords[place]), r.pose)

    def keyframes_at(self, pose: tuple[float, float, float], k: int) -> list[int]:
        """The `k` places with depth nearest a map-frame metric pose, at its heading or a turn off (nearest and
        same heading first), within `keyframe_radius_cells`."""
        coords = self.map.coords[self.has_depth]
        h = pose[2] / math.radians(self.turn_deg)
        d = np.hypot(coords[:, 0] * self.cell_m - pose[0], coords[:, 1] * self.cell_m - pose[1]) / self.cell_m
        dh = np.abs(np.remainder(coords[:, 2] - h + self.nh / 2, self.nh) - self.nh / 2)
        ok = np.flatnonzero((d <= self.cfg.keyframe_radius_cells) & (dh <= 1.0))
        order = ok[np.argsort(d[ok] + 2.0 * dh[ok])]
        return [int(self.has_depth[j]) for j in order[:k]]

    def offsets(
        self, obs_rgb: np.ndarray, robot: CameraModel, guesses: list[tuple[float, float, float]]
    ) -> list[tuple[float, GoalOffset]]:
        """The goal in the robot's frame by registration of the robot's view, started from `guesses`
        (map-frame metric poses, best first), with each fit's score (cost over coverage), best first.

        The goal keyframes are tried from every guess that faces the goal's way (within a turn): against
        them the goal photo was registered too, so the map's own error cancels (`GoalOffset.direct`). A guess
        that faces elsewhere is registered against the place nearest it instead, and the goal comes through
        the map frame: good enough to move by, not to stop on. A fit `robot_cost_ratio` times worse than the
        goal photo's is left out, and so is one that lands far from its keyframe (it fitted a look-alike)."""
        cfg = self.cfg
        goal_map = self.goal_pose()
        if goal_map is None:
            return []
        turn = math.radians(self.turn_deg)
        ref_cost = max(min(r.cost for _, r in self.goal), cfg.min_ref_cost)
        window = min(1.5 * turn, math.radians(cfg.facing_deg))
        facing = [g for g in guesses if abs(math.remainder(g[2] - goal_map[2], 2 * math.pi)) < window]
        away = [g for g in guesses if g not in facing]
        budget = cfg.registrations
        out: list[tuple[float, GoalOffset]] = []
        for place, gfit in self.goal[: cfg.robot_keyframes] if facing else []:
            kf_pose = self.metric(self.map.coords[place])
            best: Registration | None = None
            for guess in facing[:2]:
                if budget <= 0:
                    break
                budget -= 1
                r = register(self.keyframe(place), obs_rgb, robot, guess=relative(kf_pose, guess), cfg=cfg.registration)
                if r is not None and (best is None or r.cost < best.cost):
                    best = r
            if best is not None and self._fits(best, ref_cost):
                o = relative(best.pose, gfit.pose)
                out.append(
                    (
                        best.cost / max(best.coverage, 1e-3),
                        GoalOffset(o[0], o[1], o[2], place, best.cost, True, yaw_map=kf_pose[2] + best.dyaw_rad),
                    )
                )
        for guess in away if not out else []:
            for place in self.keyframes_at(guess, 1):
                if budget <= 0:
                    break
                budget -= 1
                kf_pose = self.metric(self.map.coords[place])
                r = register(self.keyframe(place), obs_rgb, robot, guess=relative(kf_pose, guess), cfg=cfg.registration)
                if r is not None and self._fits(r, ref_cost):
                    o = relative(compose(kf_pose, r.pose), goal_map)
                    out.append(
                        (
                            r.cost / max(r.coverage, 1e-3),
                            GoalOffset(o[0], o[1], o[2], place, r.cost, False, yaw_map=kf_pose[2] + r.dyaw_rad),
                        )
                    )
        return sorted(out, key=lambda t: t[0])

    def _fits(self, r: Registration, ref_cost: float) -> bool:
        return (
            self._accept(r)
            and r.cost <= self.cfg.robot_cost_ratio * ref_cost
            and math.hypot(r.dx_m, r.dy_m) <= (self.cfg.keyframe_radius_cells + 1) * self.cell_m
        )

    def decide(
        self, found: list[tuple[float, GoalOffset]], track: tuple[float, float, float] | None = None
    ) -> GoalOffset | None:
        """One offset from the keyframes' (score, offset), best score first, and the last step's offset carried
        through the move since (`track`): the one most others agree with (two keyframes, or a keyframe and the
        track), the better score among equals. Alone, with nothing to agree or disagree with, the best fit
        is taken only when it fits well (`alone_score`); a texture alias fits nearly as well as the truth."""
        if not found:
            return None
        cfg = self.cfg

        def agree(a: tuple[float, float, float], b: tuple[float, float, float]) -> bool:
            tol = cfg.agree_m + cfg.agree_frac * math.hypot(a[0], a[1])
            return math.hypot(a[0] - b[0], a[1] - b[1]) <= tol and abs(math.remainder(a[2] - b[2], 2 * math.pi)) < 0.3

        poses = [(o.x_m, o.y_m, o.yaw_rad) for _, o in found]
        support = [
            sum(agree(p, q) for j, q in enumerate(poses) if j != i) + (track is not None and agree(p, track))
            for i, p in enumerate(poses)
        ]
        i = max(range(len(found)), key=lambda k: (support[k], -found[k][0]))
        if support[i] >= 1 or (track is None and len(found) == 1 and found[0][0] <= cfg.alone_score):
            return dataclasses.replace(found[i][1], support=int(support[i]))
        return None


def invert(p: tuple[float, float, float]) -> tuple[float, float, float]:
    """The inverse of a relative pose: where the origin is, seen from `p`."""
    return relative(p, (0.0, 0.0, 0.0))


def move_pose(action_index: int, step_m: float, turn_rad: float) -> tuple[float, float, float]:
    """Where a lattice move takes the robot, in its own frame: FORWARD, BACKWARD, LEFT, RIGHT (MOVES' order)."""
    return ((step_m, 0.0, 0.0), (-step_m, 0.0, 0.0), (0.0, 0.0, turn_rad), (0.0, 0.0, -turn_rad))[action_index]


def approach_move(
    goal: tuple[float, float, float],
    *,
    odometry: Odometry,
    cfg: ApproachConfig,
    yaw_map: float = 0.0,
    blocked: set[int] = frozenset(),  # type: ignore[assignment]
) -> tuple[bool, int | None]:
    """The last metre's decision from the goal in the robot's frame: (inside the stop radius and heading,
    the index into MOVES of the first move of the shortest sequence of up to `cfg.plan_moves` lattice
    moves that brings the goal inside them, None where none does). The robot's kinematics are the
    odometry's: a turn is `turn_deg`, a step the cell displacement of its lattice heading (from `yaw_map`,
    its heading in the map frame), not always straight ahead. A move in `blocked` (found blocked here)
    does not start a sequence. Breadth first: among the sequences of the shortest length, the one that
    ends nearest the goal."""
    turn = math.radians(odometry.turn_deg)
    n = odometry.n_headings
    table = odometry.displacement * odometry.cell_m  # (n, 2) metres per FORWARD, in the map frame
    half = turn / 2 * cfg.stop_turn_frac

    def inside(p: tuple[float, float, float]) -> bool:
        return math.hypot(p[0], p[1]) < cfg.stop_radius_m and abs(p[2]) < half

    def moved(k: int, yaw: float) -> tuple[tuple[float, float, float], float]:
        """Move k in the robot's own frame, and its map-frame heading after it."""
        if k >= 2:
            d = turn if k == 2 else -turn
            return (0.0, 0.0, d), yaw + d
        dx, dy = table[int(round(yaw / turn)) % n]
        c, s = math.cos(yaw), math.sin(yaw)
        sign = 1.0 if k == 0 else -1.0
        return (sign * (c * dx + s * dy), sign * (-s * dx + c * dy), 0.0), yaw

    if inside(goal):
        return True, None
    frontier: list[tuple[tuple[float, float, float], float, int]] = [(goal, yaw_map, -1)]
    for _ in range(cfg.plan_moves):
        nxt, found = [], []
        for p, yaw, first in frontier:
            for k in range(4):
                if first < 0 and k in blocked:
                    continue
                m, yaw2 = moved(k, yaw)
                q = relative(m, p)  # the goal in the robot's frame after move k
                f = k if first < 0 else first
                if inside(q):
                    found.append((math.hypot(q[0], q[1]) + abs(q[2]) * cfg.stop_radius_m / half, f))
                nxt.append((q, yaw2, f))
        if found:
            return False, min(found)[1]
        frontier = nxt
    return False, None
