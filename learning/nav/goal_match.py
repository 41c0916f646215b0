"""Where on the map a goal image was taken, also where no demonstration stood.

A goal image that equals a place's view (same camera, same pose) is that place.
A goal no demonstration visited is, on the lattice, usually one action away from
places that were visited, but a plain pixel match does not find them: a 30 deg
turn moves the picture by 40 % of its width and a 0.2 m step enlarges it, so the
best plain match is often a far place that merely looks alike.

So each candidate goal pose u is scored by registering the goal image with the
views of u's mapped neighbours q = odo(u, a): the view at q should be the goal
image warped by what action a does to a picture, and a neighbour that does not fit
counts against u.

* A turn rotates the camera about its own vertical axis (the human camera is
  mounted above the pose it stands on), which is an exact homography of the
  image given the camera's field of view and pitch: H = K R2 R1^T K^-1.
* A forward / backward step is approximated by a zoom about a point of the
  image's vertical axis (no depth is known); zoom and centre are fitted on the
  map's own labelled transitions (`fit_moves`).

The camera model (field of view, each human camera's pitch) is the rig's
specification, like the robot's kinematics in odometry.py: a fixed property of the
sensors, not of the world or of the robot's state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ...schemas import REVERSE_ACTION, Action
from .features import features_from_spec
from .localise import MapGrid
from .odometry import MOVES, Odometry
from .place_map import PlaceMap
from .view_model import CameraModel


#: A warp that keeps less than this share of the picture registers nothing.
MIN_OVERLAP = 0.15


@dataclass
class GoalMatchConfig:
    """Scoring of goal-pose candidates (chosen on a validation task seed)."""

    exact: float = 0.9999
    """A plain match this similar is the goal itself."""
    beta: float = 30.0
    """Sharpness of a candidate's weight: exp(beta * score)."""
    reference: float = 0.8
    """A neighbour's registration score above this counts for a candidate, below it against
    (used as is when `margin` < 0)."""
    margin: float = 0.05
    """If >= 0: the reference of each camera and action is the mean score of the map's own
    transitions of that action minus this (turns register better than steps)."""
    calibration_edges: int = 200
    """Transitions per camera and action used to calibrate the references."""
    hypotheses: int = 3
    """Candidates returned."""
    two_step: bool = True
    """Also score the unmapped poses none of whose one-move neighbours is mapped (about a
    fifth of the goals no demonstration visited), by their two-move neighbours' views
    under the composed warps."""
    two_step_penalty: float = 0.3
    """Subtracted from a two-move score: a pose with a mapped neighbour is the likelier goal."""
    two_step_calibration: int = 60
    """Two-move place pairs per camera and move pair used to calibrate those references."""
    step_zoom: float = 1.14
    """How much a FORWARD step enlarges the picture (about the horizon; BACKWARD the inverse),
    fitted on the map's labelled transitions (about 1.12-1.15 on every human camera)."""


def _rotation(yaw: float, pitch: float) -> np.ndarray:
    """World-to-camera rotation (x right, y down, z forward) of a camera at yaw, pitched down."""
    f = np.array([math.cos(yaw) * math.cos(pitch), math.sin(yaw) * math.cos(pitch), -math.sin(pitch)])
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    d = np.cross(f, r)
    return np.stack([r, d, f])


def turn_homography(size: int, pitch_deg: float, turn_deg: float, fov_deg: float) -> np.ndarray:
    """Pixel map from a view to the view after turning the camera left by turn_deg."""
    fpx = (size / 2) / math.tan(math.radians(fov_deg) / 2)
    c = (size - 1) / 2
    K = np.array([[fpx, 0, c], [0, fpx, c], [0, 0, 1.0]])
    p = math.radians(pitch_deg)
    R1, R2 = _rotation(0.0, p), _rotation(math.radians(turn_deg), p)
    return K @ R2 @ R1.T @ np.linalg.inv(K)


def horizon_row(size: int, pitch_deg: float, fov_deg: float) -> float:
    """Image row of the horizon: where a step straight ahead expands the picture from."""
    fpx = (size / 2) / math.tan(math.radians(fov_deg) / 2)
    return (size - 1) / 2 - fpx * math.tan(math.radians(pitch_deg))


def zoom_matrix(size: int, z: float, cy: float) -> np.ndarray:
    c = (size - 1) / 2
    return np.array([[z, 0, (1 - z) * c], [0, z, (1 - z) * cy], [0, 0, 1.0]])


def action_warps(size: int, camera: CameraModel, turn_deg: float, step_zoom: float) -> dict[int, np.ndarray]:
    """3x3 pixel maps from a camera's view to its view after each move."""
    pitch, fov = camera.pitch_deg, camera.fov_deg
    cy = horizon_row(size, pitch, fov)
    return {
        int(Action.LEFT): turn_homography(size, pitch, turn_deg, fov),
        int(Action.RIGHT): turn_homography(size, pitch, -turn_deg, fov),
        int(Action.FORWARD): zoom_matrix(size, step_zoom, cy),
        int(Action.BACKWARD): zoom_matrix(size, 1.0 / step_zoom, cy),
    }


def warp_mask(H: np.ndarray, size: int) -> np.ndarray:
    """(size, size) bool: the pixels of a warped picture that come from the picture."""
    ones = np.ones((size, size), np.float32)
    return cv2.warpPerspective(ones, H, (size, size), flags=cv2.INTER_NEAREST, borderValue=0) > 0.5


def keeps_overlap(H: np.ndarray, size: int) -> bool:
    """Whether warp H keeps enough of a picture to register anything (a 90 deg turn of a
    75 deg view keeps nothing: such a neighbour says nothing about the goal)."""
    return bool(warp_mask(H, size).mean() >= MIN_OVERLAP)


def _pose(p: np.ndarray) -> tuple[int, int, int]:
    return int(p[0]), int(p[1]), int(p[2])


def masked_ncc(img: np.ndarray, mask: np.ndarray, views: np.ndarray) -> np.ndarray:
    """(N,) normalised cross-correlation of one (S, S, 3) image with (N, S, S, 3) views
    over `mask`, each channel centred over the mask (the features are centred over the
    whole image, which a warp's border changes)."""
    idx = mask.ravel()
    if idx.sum() < MIN_OVERLAP * idx.size:
        return np.full(len(views), -1.0, np.float32)
    g = img.reshape(-1, 3)[idx]
    g = (g - g.mean(0)).ravel()
    g /= np.linalg.norm(g) + 1e-9
    V = views.reshape(len(views), -1, 3)[:, idx]
    V = V - V.mean(1, keepdims=True)
    V = V.reshape(len(views), -1)
    return (V @ g) / (np.linalg.norm(V, axis=1) + 1e-9)


class ActionRegistration:
    """Fast `masked_ncc` of many query images against one camera's views, for each
    action's warp: the warps and so their masks are fixed, so each view is centred and
    normalised over each mask once, at construction, and a query costs one warp and one
    matrix-vector product per action (~2 ms for 3 500 places, against ~0.3 s unprepared)."""

    def __init__(
        self, views: np.ndarray, warps: dict[int, np.ndarray], rows: dict[int, np.ndarray] | None = None
    ) -> None:
        """`views` (N, S, S, 3); `rows[action]`: the views that action is scored against
        (default all), so a caller that needs few pays for few."""
        n, S = len(views), views.shape[1]
        self.size = S
        flat = views.reshape(n, S * S, 3)
        self.warps: dict[int, np.ndarray] = {}
        self.rows: dict[int, np.ndarray] = {}
        self._idx: dict[int, np.ndarray] = {}
        self._views: dict[int, np.ndarray] = {}
        for a, H in warps.items():
            if not keeps_overlap(H, S):  # e.g. a 90 deg turn: the views share nothing
                continue
            idx = np.flatnonzero(warp_mask(H, S).ravel())
            self.warps[a] = H
            self.rows[a] = np.arange(n) if rows is None else np.asarray(rows[a])
            V = flat[self.rows[a]][:, idx].astype(np.float32)
            V -= V.mean(axis=1, keepdims=True)
            V = V.reshape(len(V), -1)
            V /= np.linalg.norm(V, axis=1, keepdims=True) + 1e-9
            self._idx[a], self._views[a] = idx, np.ascontiguousarray(V)

    def scores(self, img: np.ndarray, action: int) -> np.ndarray:
        """(len(rows[action]),) NCC of `img` warped by the action with those views, over the
        warp's mask (only for the actions in `warps`: those whose warp keeps enough)."""
        S = self.size
        w = cv2.warpPerspective(
            np.asarray(img, np.float32).reshape(S, S, 3),
            self.warps[action],
            (S, S),
            flags=cv2.INTER_LINEAR,
            borderValue=0,
        )
        g = w.reshape(-1, 3)[self._idx[action]]
        g = (g - g.mean(axis=0)).ravel()
        g /= np.linalg.norm(g) + 1e-9
        return self._views[action] @ g


class GoalLocaliser:
    """Weighted hypotheses for a goal image's pose in a map's frame."""

    def __init__(self, pmap: PlaceMap, cfg: GoalMatchConfig | None = None, grid: MapGrid | None = None) -> None:
        """`grid`: the map's lattice, if the caller has built it already (MapPolicy has)."""
        self.map = pmap
        self.cfg = cfg or GoalMatchConfig()
        self.odo: Odometry = pmap.odometry
        self.grid = grid or MapGrid(pmap)
        self.size = features_from_spec(pmap.feature_spec).size
        self.views = pmap.features.reshape(len(pmap), len(pmap.cameras), self.size, self.size, 3)
        self.pose_place = {tuple(c): i for i, c in enumerate(pmap.coords.tolist())}
        self.warps = {cam: self._warps(cam) for cam in pmap.cameras}
        self._registrations: list[ActionRegistration] | None = None
        self.true_mean = self._calibrate() if self.cfg.margin >= 0 else {}
        #: per move a, the grid pose u with odo(u, a) = each place (-1 off the grid)
        self._before = {int(a): self.grid.index(self.odo.invert(pmap.coords, a)) for a in MOVES}
        self._two: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._two_ref: dict[tuple[int, int, int], float] = {}
        if self.cfg.two_step:
            self._prepare_two_step()

    def _prepare_two_step(self) -> None:
        """For each move pair (a1, a2) that does not undo itself: the places q reached by it from
        a lonely pose u (unmapped, no mapped one-move neighbour), u's key; and the references."""
        coords, odo, g = self.map.coords, self.odo, self.grid
        near = np.zeros(g.n, bool)
        for k in self._before.values():
            near[k[k >= 0]] = True
        lonely = ~g.mapped & ~near
        rng = np.random.default_rng(0)
        for a1 in MOVES:
            for a2 in MOVES:
                if a2 == REVERSE_ACTION[a1]:
                    continue
                before = odo.invert(odo.invert(coords, a2), a1)
                k = g.index(before)
                rows = np.flatnonzero((k >= 0) & lonely[np.maximum(k, 0)])
                self._two[(int(a1), int(a2))] = (rows, k[rows])
                # references: place pairs two moves apart, both mapped
                src = [i for i, p in enumerate(before.tolist()) if tuple(p) in self.pose_place]
                for c, cam in enumerate(self.map.cameras):
                    pairs = [
                        (self.pose_place[tuple(before[i])], i)
                        for i in src
                        if self.map.has_view[i, c] and self.map.has_view[self.pose_place[tuple(before[i])], c]
                    ]
                    if not pairs:
                        continue
                    pick = rng.choice(len(pairs), min(len(pairs), self.cfg.two_step_calibration), replace=False)
                    W = self.warps[cam]
                    if int(a1) not in W or int(a2) not in W or not keeps_overlap(W[int(a2)] @ W[int(a1)], self.size):
                        continue
                    H = W[int(a2)] @ W[int(a1)]
                    sc = [
                        masked_ncc(*self.warp(self.views[pairs[j][0], c], H), self.views[pairs[j][1], c][None])[0]
                        for j in pick
                    ]
                    self._two_ref[(c, int(a1), int(a2))] = float(np.mean(sc)) - self.cfg.margin

    def _calibrate(self) -> dict[tuple[int, int], float]:
        """Mean registration score of the map's consistent transitions, per camera and action."""
        E = self.map.edges[self.map.edges[:, 3] == 1]
        rng = np.random.default_rng(0)
        out = {}
        for c, cam in enumerate(self.map.cameras):
            for a, H in self.warps[cam].items():
                e = E[(E[:, 1] == a) & self.map.has_view[E[:, 0], c] & self.map.has_view[E[:, 2], c]]
                if len(e) == 0:
                    continue
                e = e[rng.choice(len(e), min(len(e), self.cfg.calibration_edges), replace=False)]
                s = [masked_ncc(*self.warp(self.views[p, c], H), self.views[q, c][None])[0] for p, _, q, _ in e]
                out[(c, a)] = float(np.mean(s))
        return out

    def _warps(self, cam: str) -> dict[int, np.ndarray]:
        """The camera's move warps that keep enough of the picture to register."""
        warps = action_warps(self.size, self.map.camera_model(cam), self.odo.turn_deg, self.cfg.step_zoom)
        return {a: H for a, H in warps.items() if keeps_overlap(H, self.size)}

    def warp(self, img: np.ndarray, H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        S = self.size
        w = cv2.warpPerspective(img.astype(np.float32), H, (S, S), flags=cv2.INTER_LINEAR, borderValue=0)
        return w, warp_mask(H, S)

    def registration(self, feat: np.ndarray) -> dict[tuple[int, int], np.ndarray]:
        """(camera, action) -> (P,) score of 'place q's view is the goal after action a'."""
        img = feat.reshape(self.size, self.size, 3)
        has = self.map.has_view
        if self._registrations is None:  # each view centred over each warp's mask once (masked_ncc, prepared)
            self._registrations = [
                ActionRegistration(self.views[:, c], self.warps[cam]) for c, cam in enumerate(self.map.cameras)
            ]
        out = {}
        for c, cam in enumerate(self.map.cameras):
            reg = self._registrations[c]
            for a in self.warps[cam]:
                out[(c, a)] = np.where(has[:, c], reg.scores(img, a), -1.0)
        return out

    def hypotheses(self, feat: np.ndarray) -> list[tuple[tuple[int, int, int], float]]:
        """[(map pose, weight)], weights summing to 1, best first."""
        cfg = self.cfg
        F = self.map.features
        plain = np.einsum("pcd,d->pc", F, feat)
        plain[~self.map.has_view] = -1.0
        best = np.unravel_index(int(np.argmax(plain)), plain.shape)
        if plain[best] >= cfg.exact:
            return [(_pose(self.map.coords[best[0]]), 1.0)]
        scores = self.candidate_scores(feat)
        if not scores:
            return [(_pose(self.map.coords[best[0]]), 1.0)]
        ranked = sorted(scores.items(), key=lambda kv: -kv[1])[: cfg.hypotheses]
        s = np.array([v for _, v in ranked])
        w = np.exp(cfg.beta * (s - s[0]))
        w /= w.sum()
        return [(u, float(x)) for (u, _), x in zip(ranked, w)]

    def candidate_scores(self, feat: np.ndarray) -> dict[tuple[int, int, int], float]:
        """Unmapped poses next to the map, scored by their mapped neighbours' registration
        (best camera): the sum of (score - reference) over the neighbours; with `two_step`,
        poses with no mapped neighbour by their two-move neighbours the same way."""
        reg = self.registration(feat)
        g = self.grid
        n = g.n
        best = np.full(n, -np.inf)
        touched = np.zeros(n, bool)
        for c in range(len(self.map.cameras)):
            acc = np.zeros(n)
            for a in MOVES:
                if (c, int(a)) not in reg:  # this camera's warp for the move registers nothing
                    continue
                k = self._before[int(a)]  # q = odo(u, a)
                ok = k >= 0
                np.add.at(acc, k[ok], (reg[(c, int(a))] - self.reference(c, int(a)))[ok])
                touched[k[ok]] = True
            best = np.maximum(best, np.where(touched, acc, -np.inf))
        if self._two:
            best = np.maximum(best, self._two_step_scores(feat) - self.cfg.two_step_penalty)
        best[g.mapped] = -np.inf
        idx = np.flatnonzero(np.isfinite(best))
        return {_pose(p): float(x) for p, x in zip(g.poses[idx], best[idx])}

    def _two_step_scores(self, feat: np.ndarray) -> np.ndarray:
        """Per pose key: the best camera's sum of (score - reference) over the two-move
        neighbours, for the lonely poses only (-inf elsewhere)."""
        img = feat.reshape(self.size, self.size, 3)
        n = self.grid.n
        best = np.full(n, -np.inf)
        for c, cam in enumerate(self.map.cameras):
            acc, touched = np.zeros(n), np.zeros(n, bool)
            for (a1, a2), (rows, keys) in self._two.items():
                ref = self._two_ref.get((c, a1, a2))
                sel = self.map.has_view[rows, c]
                if ref is None or not sel.any():
                    continue
                w, m = self.warp(img, self.warps[cam][a2] @ self.warps[cam][a1])
                np.add.at(acc, keys[sel], masked_ncc(w, m, self.views[rows[sel], c]) - ref)
                touched[keys[sel]] = True
            best = np.maximum(best, np.where(touched, acc, -np.inf))
        return best

    def reference(self, c: int, a: int) -> float:
        if (c, a) in self.true_mean:
            return self.true_mean[(c, a)] - self.cfg.margin
        return self.cfg.reference
