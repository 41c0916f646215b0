"""MapPolicy: localise on a place map with a Bayes filter, plan on its lattice, act.

    >>> policy = MapPolicy(PlaceMap.load("navworld.map.npz"))
    >>> policy.set_goal(goal_rgb)                # a human-view image of the goal
    >>> decision = policy.act(obs_rgb)           # the robot's view; decision.action

* The goal image is matched against the map's human views (the same kind of camera,
  so it is found exactly where a demonstration passed, and approximately nearby).
* The robot's pose is a belief over the map's lattice (localise.py), updated by the
  executed action and the new view at every step.
* The cost-to-go to the goal is computed over the whole lattice, mapped or not: a
  step into a mapped pose costs 1 (a demonstration stood there, so it is free), a
  step into an unmapped pose costs more (it may be a wall); a move found blocked
  (the view did not change) is removed and the plan redone. So the plan can cut
  through poses no demonstration visited, which a graph of logged places cannot.
* The action maximises the expected exp(-cost-to-go / tau) under the belief: QMDP with a
  utility that lets the hypotheses near the goal decide (`plan_tau`).
* It says it has arrived (`PolicyDecision.done`, action STAY) when its belief that the
  robot is at the goal reaches `arrive_belief`; every decision carries that belief (`arrival`).
* Where the map has depth, the last metre is decided in continuous poses (arrival.py): the goal
  photo and the robot's view registered against the same keyframes; a fit that another agrees
  with stops the robot inside the stop radius, or moves it by the shortest lattice-move sequence
  there, and overrules the belief's arrival either way.

It reads nothing from the simulator: the map file, the goal image and the robot's
own images and actions are its whole input.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from threadpoolctl import ThreadpoolController

from ...errors import UsageError
from ...schemas import Action
from ..decision import PolicyDecision, check_image
from .arrival import ApproachConfig, GoalFix, GoalOffset, approach_move, invert, move_pose
from .registration import compose, relative
from .features import features_from_spec
from .goal_match import ActionRegistration, GoalLocaliser, GoalMatchConfig, action_warps
from .localise import BeliefFilter, FilterConfig, MapGrid
from .odometry import MOVES
from .place_map import PlaceMap
from .view_model import CameraModel, ViewModel


#: A step's products are a few matrix-vector products of ~10^7 multiply-adds: one BLAS thread
#: is as fast on idle cores and never waits for another on busy ones (studies/RESULTS.md).
_BLAS = ThreadpoolController()

#: Float slack of the arrival test (a belief of exactly `arrive_belief` summed in another order).
_ARRIVE_EPS = 1e-9


@dataclass
class MapPolicyConfig:
    """Planner and goal settings of the map policy (the filter's are in `filter`)."""

    unmapped_cost: float = 0.5
    """Extra cost of a step into a pose no demonstration visited."""
    goal_candidates: int = 3
    """Places the goal image may be when it matches no place exactly."""
    goal_beta: float = 200.0
    """Sharpness of the goal's match weights."""
    exact: float = 0.99
    """A goal match this similar (cosine) is the goal itself: the same view, re-encoded."""
    filter: FilterConfig = field(default_factory=FilterConfig)
    localise_cameras: tuple[str, ...] | None = None
    """The map cameras the robot's view is matched against; None: the one mounted nearest the
    robot camera's height (the map records its cameras' heights), else all."""
    robot_camera_height_m: float = 0.9
    """The robot's camera mount (the Laikago's mast, sim/rig.py)."""
    robot_camera_pitch_deg: float = 10.0
    """... its downward pitch, and its field of view."""
    robot_camera_fov_deg: float = 75.0
    render_moves: int = 2
    """An unmapped pose's view is rendered from the places this many moves away or fewer."""
    render_radius_cells: int = 2
    """... and from the places at the same heading within this many lattice cells (Euclidean),
    the `render_radius_places` nearest: a person who walked one or two cells to the side saw
    nearly what the robot sees, and in OfficeWorld (90 deg turns of a 75 deg view) no turn
    neighbour shares any of it. 0: none."""
    render_radius_places: int = 4
    rendered_delta: float = 0.0
    """What an unmapped pose's rendered similarity loses against a mapped pose's (cosine; it
    replaces the filter's `register_delta`, the warps' one)."""
    goal_render_candidates: int = 20
    """For a goal image no place shows: re-score this many of the goal localiser's candidates
    by the human cameras' views rendered there (0: the localiser's own scores)."""
    rendered_prior: float = 1.0
    """With a view model, the filter's prior weight of an unmapped pose (a mapped one weighs 1;
    `filter.unmapped_prior` without): its rendered view is evidence as good as a place's."""
    goal_render_nearest: int = 60
    """... and this many more: the unmapped poses whose rendered robot view is most like the
    goal image (one product over all of them). The localiser's candidates need a mapped
    neighbour under a warp that keeps some of the picture, which OfficeWorld's unvisited
    goals mostly lack."""
    goal_render_places: int = 10
    """... and this many places whose own views are most like it (a goal photo of a mapped place
    by another camera, at another time: never the same bytes)."""
    goal_render_beta: float = 60.0
    """Sharpness of those candidates' weights: exp(beta * similarity)."""
    plan_tau: float = 1.5
    """The action maximises the expected exp(-cost-to-go / plan_tau) under the belief (moves): a
    pose hypothesis near the goal, where one wrong move costs the episode, outweighs a far one (a
    look-alike place), whose moves all cost about the same. 0: the expected cost-to-go (QMDP)."""
    arrive_belief: float = 0.5
    """The policy declares arrival (`PolicyDecision.done`, action STAY) when its probability
    that the robot is at the goal, the sum over the goal hypotheses of weight x belief at that
    pose, is at least this (0..1; above 1: never)."""
    use_view_model: bool = True
    """Where the map has depth (view_model.py), compare the robot's view with the robot camera's
    view rendered at each pose from the places' point clouds: at mapped poses from the place
    itself, at unmapped ones from the places nearby (`render_moves`, `render_radius_cells`). Else plain matching of the
    localisation camera, and registration under warps at unmapped poses."""
    goal_match: GoalMatchConfig | None = field(default_factory=GoalMatchConfig)
    """Locate a goal no place shows by registering it with its would-be neighbours'
    views (goal_match.py); None: the best plain matches' places."""
    approach: ApproachConfig | None = field(default_factory=ApproachConfig)
    """The last metre in continuous poses (arrival.py): where the map has depth, the goal photo and the
    robot's view registered against the same keyframes decide the stop and the last move; None: the
    belief on the lattice alone."""
    register_unmapped: bool = True
    """Score the robot's view at unmapped poses by registering it with their mapped
    neighbours' views (the goal localiser's warps, on the localisation camera): a start no
    demonstration passed can then be found."""


@dataclass
class _Renders:
    """What the view model rendered at start-up, and what set_goal renders goals from."""

    model: ViewModel
    sources: dict[int, list[int]]
    """Unmapped grid pose -> the places its views are rendered from."""
    human_cameras: list[CameraModel]
    places: np.ndarray
    """Places with a rendered robot view, and those views' features (rows)."""
    place_features: np.ndarray
    poses: np.ndarray
    """Unmapped grid poses with a rendered robot view, and its features."""
    pose_features: np.ndarray


class MapPolicy:
    """A `Policy` (set_goal, act) that navigates on a PlaceMap."""

    def __init__(self, pmap: PlaceMap, cfg: MapPolicyConfig | None = None) -> None:
        self.map = pmap
        self.cfg = cfg or MapPolicyConfig()
        self.grid = MapGrid(pmap)
        rendering = self.cfg.use_view_model and pmap.depth is not None
        fcfg = (
            replace(self.cfg.filter, unmapped_prior=self.cfg.rendered_prior, register_delta=self.cfg.rendered_delta)
            if rendering
            else self.cfg.filter
        )
        self.filter = BeliefFilter(self.grid, fcfg)
        self.features = features_from_spec(pmap.feature_spec)
        F, has = pmap.features, pmap.has_view
        self.goal_localiser = GoalLocaliser(pmap, self.cfg.goal_match, self.grid) if self.cfg.goal_match else None
        self._views = F[has]  # (V, D) every human view of the map
        self._view_place = np.nonzero(has)[0]  # its place
        cams = self._localise_cameras()
        obs = has & np.isin(np.array(pmap.cameras), cams)[None, :]
        self._renders = self._render_robot_views() if rendering else None
        if self._renders is not None:  # a place with a rendered robot view is matched by it alone
            obs[self._renders.places] = False
        self._obs_views, self._obs_view_place = F[obs], np.nonzero(obs)[0]  # what robot views are matched to
        # one localisation camera: one view per place, so a plain assignment takes the max
        self._obs_unique = len(np.unique(self._obs_view_place)) == len(self._obs_view_place)
        self._registration = (
            self._neighbour_registration(cams) if self.cfg.register_unmapped and self._renders is None else None
        )
        self._blocked = np.zeros((len(Action), self.grid.n), bool)
        self._fails = 0
        """Consecutive moves whose view did not change."""
        self._cost_to_go: np.ndarray | None = None
        self._goal_states: list[tuple[int, float]] = []
        self._last: tuple[Action, np.ndarray] | None = None
        self.latencies_s: list[float] = []
        self.fix = GoalFix(pmap, self.cfg.approach) if self.cfg.approach and pmap.depth is not None else None
        self.last_offset: GoalOffset | None = None
        """The goal in the robot's frame at the last step, where registration placed both (diagnostics)."""
        self._track: tuple[float, float, float] | None = None
        """The last offset accepted, carried through every move since (the next step's check)."""
        self._track_age = 0
        """Steps since the carried offset was last confirmed by a fit."""
        self._robot = CameraModel(
            self.cfg.robot_camera_height_m, self.cfg.robot_camera_pitch_deg, self.cfg.robot_camera_fov_deg
        )

    # -- matching ------------------------------------------------------------------------

    def _localise_cameras(self) -> list[str]:
        if self.cfg.localise_cameras:
            unknown = set(self.cfg.localise_cameras) - set(self.map.cameras)
            if unknown:
                raise UsageError(f"localise_cameras {sorted(unknown)}: the map has {', '.join(self.map.cameras)}")
            return list(self.cfg.localise_cameras)
        heights = self.map.info.get("camera_heights_m") or {}
        known = [c for c in self.map.cameras if c in heights]
        if not known:
            return list(self.map.cameras)
        return [min(known, key=lambda c: abs(float(heights[c]) - self.cfg.robot_camera_height_m))]

    def _neighbour_registration(self, cams: list[str]) -> tuple[ActionRegistration, dict[int, np.ndarray]]:
        """The localisation camera's views prepared for registration, each move scoring only
        the places it leads to from an unmapped pose; and, per move, that pose u
        (odo(u, move) = the place) for each scored place."""
        pm, g = self.map, self.grid
        cam = cams[0]
        c = pm.cameras.index(cam)
        size = self.features.size
        warps = action_warps(
            size,
            pm.camera_model(cam),
            pm.odometry.turn_deg,
            (self.cfg.goal_match or GoalMatchConfig()).step_zoom,
        )
        rows, before = {}, {}
        for m in MOVES:
            u = g.index(pm.odometry.invert(pm.coords, m))
            keep = np.flatnonzero((u >= 0) & pm.has_view[:, c] & ~g.mapped[np.maximum(u, 0)])
            rows[int(m)], before[int(m)] = keep, u[keep]
        return ActionRegistration(pm.features[:, c].reshape(len(pm), size, size, 3), warps, rows), before

    def _render_robot_views(self) -> _Renders:
        """The robot camera's view rendered at every mapped pose (from its place) and every
        unmapped pose with mapped places nearby (from theirs), as features."""
        pm, g, cfg = self.map, self.grid, self.cfg
        assert pm.depth is not None and pm.colour is not None
        ref = pm.info["view_reference"]
        h, p, fov = pm.info["camera_models"][ref]
        vm = ViewModel(pm.coords, pm.depth, pm.colour, CameraModel(h, p, fov), pm.odometry)
        robot = CameraModel(cfg.robot_camera_height_m, cfg.robot_camera_pitch_deg, cfg.robot_camera_fov_deg)
        size = self.features.size
        has_depth = pm.depth[:, 0] > 0
        places, pf = [], []
        for q in np.flatnonzero(has_depth):
            f = vm.feature(pm.coords[q], vm.cloud([int(q)]), robot, size)
            if f is not None:
                places.append(q)
                pf.append(f)
        place_at = np.full(g.n, -1, dtype=np.int64)
        place_at[g.place_state] = np.arange(len(pm))
        # u's sources: the places with depth within `render_moves` moves of it, and those beside it
        unmapped = np.flatnonzero(~g.mapped)
        reach = [unmapped]
        for _ in range(cfg.render_moves):
            last = reach[-1]
            reach.append(np.where(last[None] >= 0, g.next[list(MOVES)][:, np.maximum(last, 0)], -1).reshape(-1))
        within = np.concatenate([r.reshape(-1, len(unmapped)) for r in reach[1:]], axis=0).T  # (unmapped, K)
        near = np.where(within >= 0, place_at[np.maximum(within, 0)], -1)
        near = np.where((near >= 0) & has_depth[np.maximum(near, 0)], near, -1)
        near = np.concatenate([near, self._side_sources(unmapped, place_at, has_depth)], axis=1)
        sources: dict[int, list[int]] = {}
        for u, row in zip(unmapped.tolist(), near):
            qs = sorted({int(x) for x in row if x >= 0})
            if qs:
                sources[u] = qs
        poses, uf = [], []
        for u, qs in sources.items():
            f = vm.feature(g.poses[u], vm.cloud(qs), robot, size)
            if f is not None:
                poses.append(u)
                uf.append(f)
        humans = [
            CameraModel(*pm.info["camera_models"][c]) for c in pm.cameras if c in pm.info.get("camera_models", {})
        ]
        D = self.features.dim
        return _Renders(
            vm,
            sources,
            humans,
            np.array(places, np.int64),
            np.array(pf, np.float32).reshape(-1, D),
            np.array(poses, np.int64),
            np.array(uf, np.float32).reshape(-1, D),
        )

    def _side_sources(self, unmapped: np.ndarray, place_at: np.ndarray, has_depth: np.ndarray) -> np.ndarray:
        """(unmapped, render_radius_places) the nearest places with depth at the same heading
        within `render_radius_cells` of each unmapped pose; -1 where fewer."""
        R, k = self.cfg.render_radius_cells, self.cfg.render_radius_places
        offsets = sorted(
            ((dx, dy) for dx in range(-R, R + 1) for dy in range(-R, R + 1) if 0 < dx * dx + dy * dy <= R * R),
            key=lambda o: o[0] ** 2 + o[1] ** 2,
        )
        if not offsets or k <= 0:
            return np.full((len(unmapped), 0), -1, np.int64)
        poses = self.grid.poses[unmapped]
        found = np.full((len(unmapped), len(offsets)), -1, np.int64)
        for j, (dx, dy) in enumerate(offsets):  # nearest first
            i = self.grid.index(poses + np.array([dx, dy, 0]))
            q = np.where(i >= 0, place_at[np.maximum(i, 0)], -1)
            found[:, j] = np.where((q >= 0) & has_depth[np.maximum(q, 0)], q, -1)
        # keep each row's first k found: a stable sort puts the found ones first, nearest first
        order = np.argsort(found < 0, axis=1, kind="stable")[:, :k]
        return np.take_along_axis(found, order, axis=1)

    def unmapped_similarity(self, f: np.ndarray) -> np.ndarray | None:
        """(n,) per grid pose: the similarity of view feature `f` to the robot's view rendered
        there (view model), or else the best registration of `f` with a mapped neighbour's
        view for the move leading there; -inf where none (and at mapped poses)."""
        if self._renders is not None:
            out = np.full(self.grid.n, -np.inf)
            out[self._renders.poses] = self._renders.pose_features @ f
            return out
        if self._registration is None:
            return None
        reg, before = self._registration
        img = f.reshape(reg.size, reg.size, 3)
        out = np.full(self.grid.n, -np.inf)
        for m in reg.warps:  # one move leads from each pose to one pose: u is unique
            u = before[m]
            out[u] = np.maximum(out[u], reg.scores(img, m))
        return out

    def place_similarity(self, rgb: np.ndarray) -> np.ndarray:
        """(P,) best cosine similarity of the image to each place's views (every camera)."""
        out = np.full(len(self.map), -1.0, dtype=np.float32)
        np.maximum.at(out, self._view_place, self._views @ self.features.encode(rgb)[0])
        return out

    def observed_similarity(self, f: np.ndarray) -> np.ndarray:
        """(P,) similarity of the robot's view feature `f` to each place's localisation-camera
        view(s), the best where a place has several (np.maximum.at costs ~8 ms a step here)."""
        out = np.full(len(self.map), -1.0, dtype=np.float32)
        if self._obs_unique:
            out[self._obs_view_place] = self._obs_views @ f
        else:
            np.maximum.at(out, self._obs_view_place, self._obs_views @ f)
        if self._renders is not None:  # the robot's own view rendered at the place, where it could be
            out[self._renders.places] = self._renders.place_features @ f
        return out

    # -- Policy ----------------------------------------------------------------------------

    def set_goal(self, goal_rgb: np.ndarray) -> None:
        """Match the goal image to the map and plan to it; resets the belief (a new episode)."""
        check_image(goal_rgb, "the goal image")
        sim = self.place_similarity(goal_rgb)
        order = np.argsort(-sim)
        if sim[order[0]] >= self.cfg.exact:
            picks = [(int(self.grid.place_state[order[0]]), 1.0)]
        elif self.goal_localiser is not None:
            feat = self.features.encode(goal_rgb)[0]
            picks = (
                self._rendered_goal(feat, sim) if self._renders is not None and self.cfg.goal_render_candidates else []
            )
            if not picks:
                hyp = self.goal_localiser.hypotheses(feat)
                idx = self.grid.index(np.array([u for u, _ in hyp]))
                picks = [(int(i), w) for i, (_, w) in zip(idx, hyp) if i >= 0]
        else:
            top = order[: self.cfg.goal_candidates]
            w = np.exp(self.cfg.goal_beta * (sim[top] - sim[top[0]]))
            picks = [(int(self.grid.place_state[p]), float(x)) for p, x in zip(top, w / w.sum())]
        total = sum(w for _, w in picks)
        self._goal_states = [(i, w / total) for i, w in picks]
        self._blocked[:] = False
        self._fails = 0
        self.filter.reset()
        self._last = None
        self.last_offset = None
        self._track, self._track_age = None, 0
        if self.fix is not None:
            ranked = sorted(self._goal_states, key=lambda t: -t[1])
            # a goal that is a place's own picture (the same view, re-encoded) is at that place's cell: the lattice
            # plan goes to it exactly, and the last metre has nothing to add
            if sim[order[0]] < self.cfg.exact:
                self.fix.set_goal(goal_rgb, [self.grid.poses[i] for i, _ in ranked[:3]])
            else:
                self.fix.goal = []
        self._plan()

    def _rendered_goal(self, feat: np.ndarray, place_sim: np.ndarray) -> list[tuple[int, float]]:
        """Goal hypotheses for an image no place shows exactly: the goal localiser's best candidates
        (registration under warps), the unmapped poses whose rendered robot view is most like it
        and the places whose views are (`goal_render_places`), all re-scored alike by each human
        camera's view rendered there (a place's from its own picture)."""
        r = self._renders
        assert self.goal_localiser is not None and r is not None
        cfg = self.cfg
        scores = self.goal_localiser.candidate_scores(feat)
        ranked = sorted(scores, key=lambda u: -scores[u])[: cfg.goal_render_candidates]
        candidates = [int(i) for i in self.grid.index(np.array(ranked).reshape(-1, 3)) if i >= 0]
        if cfg.goal_render_nearest > 0:
            candidates += r.poses[np.argsort(-(r.pose_features @ feat))[: cfg.goal_render_nearest]].tolist()
        own = {int(self.grid.place_state[p]): [int(p)] for p in np.argsort(-place_sim)[: cfg.goal_render_places]}
        candidates += list(own)
        found = []
        for i in dict.fromkeys(candidates):  # once each, in order
            srcs = own.get(i) or r.sources.get(i)
            if not srcs:
                continue
            best = -1.0
            cloud = r.model.cloud(srcs)  # one cloud for every human camera
            for cam in r.human_cameras:
                f = r.model.feature(self.grid.poses[i], cloud, cam, self.features.size)
                if f is not None:
                    best = max(best, float(f @ feat))
            found.append((int(i), best))
        if not found:
            return []
        found.sort(key=lambda t: -t[1])
        top = found[: (cfg.goal_match or GoalMatchConfig()).hypotheses]
        w = np.exp(cfg.goal_render_beta * (np.array([x for _, x in top]) - top[0][1]))
        return [(i, float(x)) for (i, _), x in zip(top, w / w.sum())]

    def act(self, obs_rgb: np.ndarray) -> PolicyDecision:
        if self._cost_to_go is None:
            raise UsageError("MapPolicy.act called before set_goal")
        check_image(obs_rgb, "the observation")
        t0 = time.perf_counter()
        with _BLAS.limit(limits=1, user_api="blas"):
            action, f = self._step(obs_rgb)
            arrival = self.arrival_probability()
            done = arrival >= self.cfg.arrive_belief - _ARRIVE_EPS
            offset = self._goal_offset(obs_rgb)
            self.last_offset = offset
            if offset is not None:  # continuous poses decide the last metre where registration placed both
                done, action = self._approach(offset, action, done)
                self._last = (action, f)
                if done:  # the arrival it reports stays the policy's own: at least the threshold it stopped at
                    arrival = max(arrival, self.cfg.arrive_belief)
            if done:
                action = Action.STAY  # it stays: a later step must not carry the belief on
                self._last = (action, f)
        latency = time.perf_counter() - t0
        self.latencies_s.append(latency)
        b = self.filter.belief
        return PolicyDecision(
            action=action, plan=[action], latency_s=latency, confidence=float(b.max()), done=done, arrival=arrival
        )

    def _goal_offset(self, obs_rgb: np.ndarray) -> GoalOffset | None:
        """The goal in the robot's frame by registration, started from the last offset carried through the
        move since, from the belief's best pose where it is near the goal, and from the goal's own pose (the
        belief can be wrong while the robot is there)."""
        fix, cfg = self.fix, self.cfg.approach
        if fix is None or cfg is None or not fix.goal:
            return None
        goal = fix.goal_pose()
        assert goal is not None
        guesses: list[tuple[float, float, float]] = []
        if self._track is not None:
            guesses.append(compose(goal, invert(self._track)))
        best = fix.metric(self.grid.poses[self.filter.best()])
        if math.hypot(best[0] - goal[0], best[1] - goal[1]) <= cfg.near_cells * fix.cell_m:
            guesses.append(best)
        guesses.append(goal)
        if self._track is None:  # no offset to carry: the robot may stand at the goal facing elsewhere
            turn = math.radians(fix.turn_deg)
            guesses += [(goal[0], goal[1], goal[2] + k * turn) for k in (1, -1, 2, -2)]
        distinct: list[tuple[float, float, float]] = []
        for g in guesses:  # one registration per distinct guess
            if all(
                math.hypot(g[0] - q[0], g[1] - q[1]) > fix.cell_m or abs(math.remainder(g[2] - q[2], 2 * math.pi)) > 0.2
                for q in distinct
            ):
                distinct.append(g)
        found = fix.offsets(obs_rgb, self._robot, distinct)
        o = fix.decide(found, self._track)
        if o is not None:
            self._track, self._track_age = (o.x_m, o.y_m, o.yaw_rad), 0
            return o
        if self._track is not None and self._track_age < cfg.carry_steps:
            # no fit to believe this step: the last one carried through the moves since, to move by (never to
            # stop on), so that the plan and the last metre do not take turns and undo each other's moves
            self._track_age += 1
            x, y, yaw = self._track
            # the robot's map-frame heading by the carried offset: the goal's heading less the offset's
            return GoalOffset(x, y, yaw, -1, 0.0, support=0, direct=False, yaw_map=goal[2] - yaw)
        self._track = None
        return None

    def _approach(self, o: GoalOffset, planned: Action, believed: bool) -> tuple[bool, Action]:
        """The last metre by the registered goal `o`, beside the lattice belief's own arrival (`believed`).

        A fit that another agrees with (`o.support`) decides: stop inside the stop radius and heading (only
        by a goal keyframe, `o.direct`), else the first move of the shortest lattice-move sequence that
        brings the goal inside (arrival.approach_move), else the map's plan. A fit alone may move the robot
        but never overrules the belief's arrival either way."""
        cfg = self.cfg.approach
        assert cfg is not None
        odo = self.map.odometry
        blocked = {k for k, a in enumerate(MOVES) if self._blocked[int(a), self.filter.best()]}
        inside, move = approach_move(
            (o.x_m, o.y_m, o.yaw_rad), odometry=odo, cfg=cfg, yaw_map=o.yaw_map, blocked=blocked
        )
        sure = o.support >= 1
        if inside:
            return (True, Action.STAY) if (o.direct and sure) or believed else (False, planned)
        if believed and not sure:
            return True, Action.STAY
        return False, MOVES[move] if move is not None else planned

    def arrival_probability(self) -> float:
        """The belief that the robot is at the goal now (0..1): the sum over the goal
        hypotheses of each one's weight times the belief at its pose."""
        b = self.filter.belief
        return float(min(1.0, sum(w * b[i] for i, w in self._goal_states)))

    def _step(self, obs_rgb: np.ndarray) -> tuple[Action, np.ndarray]:
        """Move and reweight the belief by the last action and this view; choose the next move."""
        f = self.features.encode(obs_rgb)[0]
        if self._last is not None:
            action, f_prev = self._last
            # an unchanged view: the move did not happen (a wall, or a slip); a move into a pose a
            # person stood at (mapped) was a slip unless it fails twice in a row
            unchanged = action != Action.STAY and float(f @ f_prev) >= self.cfg.filter.blocked_same
            self._fails = self._fails + 1 if unchanged else 0
            if unchanged and (self._fails >= 2 or not self._into_mapped(action)):
                self._learn_blocked(action)
            self.filter.move(action, blocked=unchanged)
            if self._track is not None and action != Action.STAY and not unchanged:
                odo = self.map.odometry
                k = MOVES.index(action)
                self._track = relative(move_pose(k, odo.step_m, math.radians(odo.turn_deg)), self._track)
        self.filter.observe(self.observed_similarity(f), self.unmapped_similarity(f))
        action = self._choose()
        self._last = (action, f)
        return action, f

    # -- planning ----------------------------------------------------------------------------

    def _step_cost(self) -> np.ndarray:
        return np.where(self.grid.mapped, 1.0, 1.0 + self.cfg.unmapped_cost)

    def _plan(self) -> None:
        """Expected cost-to-go over the goal candidates (value iteration, vectorised)."""
        g = self.grid
        cost = self._step_cost()
        total = np.zeros(g.n)
        for state, w in self._goal_states:
            total += w * self._dist_to(state, cost)
        self._cost_to_go = total

    def _dist_to(self, goal: int, cost: np.ndarray) -> np.ndarray:
        g = self.grid
        big = 1e6
        D = np.full(g.n, big)
        D[goal] = 0.0
        nxt = g.next[list(MOVES)]  # (4, n)
        valid = (nxt >= 0) & ~self._blocked[list(MOVES)]
        step = np.where(valid, cost[np.where(nxt >= 0, nxt, 0)], big)
        for _ in range(4 * (g.nx + g.ny) * g.nh):
            cand = np.min(step + D[np.where(nxt >= 0, nxt, 0)], axis=0)
            cand[goal] = 0.0
            newD = np.minimum(D, cand)
            if np.array_equal(newD, D):
                break
            D = newD
        # A pose the goal cannot be reached from costs a little more than the worst one it can:
        # at 1e6, a sliver of belief there could outweigh the whole rest in the QMDP sum.
        reachable = D < big
        return np.where(reachable, D, D[reachable].max() + 1.0)

    def _choose(self) -> Action:
        g, b, D = self.grid, self.filter.belief, self._cost_to_go
        assert D is not None
        cost = self._step_cost()
        support = np.flatnonzero(b > 1e-6 * b.max())
        w = b[support] / b[support].sum()
        q = np.empty((len(MOVES), len(support)))
        for i, a in enumerate(MOVES):
            nxt = g.next[int(a)][support]
            ok = (nxt >= 0) & ~self._blocked[int(a)][support]
            q[i] = np.where(ok, cost[np.where(ok, nxt, 0)] + D[np.where(ok, nxt, 0)], D[support] + 1.0)
        if self.cfg.plan_tau > 0:
            return MOVES[int(np.argmax(np.exp(-(q - q.min()) / self.cfg.plan_tau) @ w))]
        return MOVES[int(np.argmin(q @ w))]

    def _into_mapped(self, action: Action) -> bool:
        """The move leads, from the belief's best pose, into a pose a demonstration stood at."""
        nxt = int(self.grid.next[int(action)][self.filter.best()])
        return nxt >= 0 and bool(self.grid.mapped[nxt])

    def _learn_blocked(self, action: Action) -> None:
        """The move did not happen: block it from the poses the robot most likely was at,
        and raise their cost-to-go to what their other moves give (the LRTA* update: costs
        only rise, so the robot cannot turn back and forth in front of a wall for ever;
        a full replan would cost tens of ms per goal)."""
        b = self.filter.belief
        likely = np.flatnonzero(b >= 0.5 * b.max())
        self._blocked[int(action), likely] = True
        D, cost, g = self._cost_to_go, self._step_cost(), self.grid
        assert D is not None
        nxt = g.next[list(MOVES)][:, likely]
        ok = (nxt >= 0) & ~self._blocked[list(MOVES)][:, likely]
        via = np.where(ok, cost[np.where(ok, nxt, 0)] + D[np.where(ok, nxt, 0)], np.inf).min(axis=0)
        # a pose with every move blocked keeps its cost: an infinite one would make the utilities NaN
        keep = np.isfinite(via)
        D[likely[keep]] = np.maximum(D[likely[keep]], via[keep])


def load_map_policy(path: str | Path, *, world: str | None = None, cfg: MapPolicyConfig | None = None) -> MapPolicy:
    """The map policy of a map file; `world` (where it will drive) must be the map's."""
    pmap = PlaceMap.load(path)
    if world is not None and world != pmap.world:
        raise UsageError(f"{path}: a map of {pmap.world}, not of {world}")
    return MapPolicy(pmap, cfg)
