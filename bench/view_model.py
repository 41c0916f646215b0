"""The view model's speed: renders, the plane sweep, a map build and the map policy's start-up,
each by the product and by a plain numpy reference of the same maths, side by side in one run.

The references are the textbook forms the product's code replaced: broadcasts over an axis of
length 3, a pixel's colour moved as three items, one projection and one remap per sweep depth at
every place, a place's point cloud made again each time it is drawn, the bridge check's scores
rendered again for every placement and its neighbours found by odometry's array calls. The product does the same
arithmetic in another order of loops, so every output is bit-identical. The map build and the
map policy are run twice, once with the references patched in, on the same logs.

Prints one JSON line: seconds (or milliseconds per call) of each, the ratio reference / product,
and whether the outputs agree.

    python bench/view_model.py                # the nav-map tests' logs: 150 demos x 10 steps, NavWorld, 64 px
    python bench/view_model.py -n 60 --steps 10
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from legnav.learning.data.datasets import StepTable
from legnav.learning.nav import view_model
from legnav.learning.nav.map_policy import MapPolicy
from legnav.learning.nav.mapping import map_build, stereo
from legnav.learning.nav.goal_match import masked_ncc
from legnav.learning.nav.mapping.map_build import MAP_FRAME_SIZE, build_place_map
from legnav.learning.nav.mapping.map_verify import BridgeVerifier
from legnav.learning.nav.odometry import MOVES
from legnav.learning.nav.place_map import PlaceMap
from legnav.learning.nav.view_model import CameraModel, ViewModel, rays
from legnav.schemas import Source
from legnav.sim import make_world
from legnav.sim.collect import collect_demos


def _reference_project(X: np.ndarray, C: np.ndarray, R: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    Xc = (X - C) @ R.T
    p = Xc @ K.T
    return p[:, :2] / np.maximum(p[:, 2:3], 1e-6), Xc[:, 2]


def _reference_points(self: ViewModel, place: int) -> np.ndarray:
    C, R = self.reference.pose(*self._metric(self.coords[place]))
    return C + (self.depth[place].astype(np.float32)[:, None] * self._rays) @ R


def _reference_render(
    self: ViewModel, pose: np.ndarray, cloud: tuple[np.ndarray, np.ndarray], camera: CameraModel, out_size: int
) -> tuple[np.ndarray, np.ndarray]:
    S = self.size
    X, col = cloud
    C, R = camera.pose(*self._metric(pose))
    uv, z = _reference_project(X, C, R, camera.intrinsics(S))
    u, v = np.round(uv[:, 0]).astype(np.int64), np.round(uv[:, 1]).astype(np.int64)
    ok = (z > 0.05) & (u >= 0) & (u < S) & (v >= 0) & (v < S)
    order = np.argsort(-z[ok])  # far first: the nearest point is written last
    img = np.zeros((S, S, 3), np.float32)
    hit = np.zeros((S, S), np.uint8)
    img[v[ok][order], u[ok][order]] = col[ok][order]
    hit[v[ok][order], u[ok][order]] = 1
    grown = cv2.dilate(hit, np.ones((3, 3), np.uint8)) > 0
    hole = grown & (hit == 0)
    img[hole] = cv2.dilate(img, np.ones((3, 3), np.uint8))[hole]
    if out_size != S:
        small = cv2.resize(img, (out_size, out_size), interpolation=cv2.INTER_AREA)
        cover = cv2.resize(grown.astype(np.float32), (out_size, out_size), interpolation=cv2.INTER_AREA) > 0.99
        return np.asarray(small, np.float32), np.asarray(cover, bool)
    return img, grown


def _reference_stereo(images: dict[str, np.ndarray], cams: dict[str, CameraModel], reference: str) -> np.ndarray:
    ref = np.asarray(images[reference], np.float32)
    S = ref.shape[0]
    rc = cams[reference]
    C, R = rc.pose(0.0, 0.0, 0.0)
    dirs = rays(S, rc) @ R
    flat = ref.reshape(-1, 3)
    cost = np.zeros((len(stereo.SWEEP_DEPTHS), S * S), np.float32)
    for name, img in images.items():
        if name == reference:
            continue
        Co, Ro = cams[name].pose(0.0, 0.0, 0.0)
        K = cams[name].intrinsics(S)
        other = np.asarray(img, np.float32)
        for k, t in enumerate(stereo.SWEEP_DEPTHS):
            uv, z = _reference_project(C + t * dirs, Co, Ro, K)
            smp = cv2.remap(
                other,
                uv[:, 0].astype(np.float32).reshape(S, S),
                uv[:, 1].astype(np.float32).reshape(S, S),
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=(-1e3, -1e3, -1e3),
            ).reshape(-1, 3)
            err = np.abs(smp - flat).sum(axis=1)
            err[(z <= 0) | (smp[:, 0] < -100)] = 200.0
            cost[k] += cv2.boxFilter(err.reshape(S, S), -1, (5, 5)).ravel()
    return stereo.SWEEP_DEPTHS[np.argmin(cost, axis=0)].astype(np.float32)


def _reference_score(self: BridgeVerifier, poses: np.ndarray, part: list[int]) -> float:
    cfg = self.cfg
    inside = set(part)
    total = 0.0
    for pose, place in zip(poses[: cfg.places], part[: cfg.places]):
        if not self.F[place].any():
            continue
        srcs = _reference_sources(self, pose, inside)
        if not srcs:
            continue
        img, mask = self.vm.render(pose, self.vm.cloud(srcs), self.vm.reference, self.size)
        if mask.mean() < view_model.MIN_COVERAGE:
            continue
        view = self.F[place].reshape(1, self.size, self.size, 3)
        total += float(masked_ncc(img, mask, view)[0]) - cfg.floor
    return total


def _reference_sources(self: BridgeVerifier, pose: np.ndarray, inside: set[int]) -> list[int]:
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
    for m in MOVES:
        for nb in (self.odo.apply(pose[None], m)[0], self.odo.invert(pose[None], m)[0]):
            q = key.get(tuple(int(x) for x in nb))
            if q is not None and q not in inside and q not in out:
                out.append(q)
    return [q for q in out if self.has_depth[q]]


@contextmanager
def _references() -> Iterator[None]:
    """The view model and the plane sweep replaced by the references, wherever the product calls them."""
    saved = (ViewModel.render, ViewModel.points, map_build.stereo_depth, BridgeVerifier._score)
    ViewModel.render, ViewModel.points = _reference_render, _reference_points  # type: ignore[method-assign]
    map_build.stereo_depth = _reference_stereo
    BridgeVerifier._score = _reference_score  # type: ignore[method-assign]
    try:
        yield
    finally:
        ViewModel.render, ViewModel.points, map_build.stereo_depth, BridgeVerifier._score = saved  # type: ignore[method-assign]


def _timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def _same_map(a: PlaceMap, b: PlaceMap) -> bool:
    names = ("coords", "features", "has_view", "edges", "depth", "colour")
    return all(np.array_equal(getattr(a, n), getattr(b, n)) for n in names) and a.info == b.info


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-n", type=int, default=150, help="demonstrations (default 150)")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--renders", type=int, default=400, help="render calls timed each way (default 400)")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory(prefix="legnav-bench-vm-") as tmp:
        root = Path(tmp)
        world = make_world("navworld", image_size=64, disk_cache=False)
        try:
            collect_demos(world, root / "human", n=args.n, steps=args.steps, seed=5, progress=False)
        finally:
            world.close()
        table = StepTable.load([root / "human"], size=MAP_FRAME_SIZE, progress=False)

        def build() -> PlaceMap:
            return build_place_map(table, world="navworld", labels=(Source.EXPERT,))

        with _references():
            ref_build_s, ref_map = _timed(build)
            ref_policy_s, _ = _timed(lambda: MapPolicy(ref_map))
        build_s, pmap = _timed(build)
        policy_s, _ = _timed(lambda: MapPolicy(pmap))
        out: dict[str, Any] = {
            "logs": f"{args.n} x {args.steps} steps, navworld 64 px",
            "map_build_s": {"reference": round(ref_build_s, 2), "product": round(build_s, 2)},
            "map_build_ratio": round(ref_build_s / build_s, 2),
            "maps_identical": _same_map(ref_map, pmap),
            "map_policy_start_s": {"reference": round(ref_policy_s, 2), "product": round(policy_s, 2)},
            "map_policy_start_ratio": round(ref_policy_s / policy_s, 2),
        }

        # one call at a time: renders of a place's neighbours' clouds, the robot's camera and the reference's
        ref_cam = CameraModel(*pmap.info["camera_models"][pmap.info["view_reference"]])
        robot = CameraModel(0.4, 10.0, 75.0)
        vm = ViewModel(pmap.coords, pmap.depth, pmap.colour, ref_cam, pmap.odometry)
        assert pmap.depth is not None
        has = np.flatnonzero(pmap.depth[:, 0] > 0)
        rng = np.random.default_rng(0)
        jobs = [[int(p) for p in rng.choice(has, 5, replace=False)] for _ in range(args.renders // 2)]
        renders = {}
        for name, render, points in (
            ("reference", _reference_render, _reference_points),
            ("product", view_model.ViewModel.render, view_model.ViewModel.points),
        ):
            imgs = []
            t = time.perf_counter()
            for srcs in jobs:
                cloud = (
                    np.concatenate([points(vm, p) for p in srcs]),
                    np.concatenate([vm.colour[p] for p in srcs]).astype(np.float32),
                )
                for cam, size in ((ref_cam, 64), (robot, 32)):
                    imgs.append(render(vm, pmap.coords[srcs[0]] + np.array([1, 0, 0]), cloud, cam, size)[0])
            renders[name] = ((time.perf_counter() - t) / (2 * len(jobs)), imgs)
        same = [np.array_equal(a, b) for a, b in zip(renders["reference"][1], renders["product"][1])]
        out["render_ms"] = {k: round(v[0] * 1e3, 3) for k, v in renders.items()}
        out["render_ratio"] = round(renders["reference"][0] / renders["product"][0], 2)
        out["renders_identical"] = f"{sum(same)}/{len(same)}"

        cams = {c: CameraModel(*m) for c, m in pmap.info["camera_models"].items()}
        ref = pmap.info["view_reference"]
        hi = StepTable.load(table.logs, size=stereo.VIEW_SIZE, progress=False)
        places = [{c: hi.image(s, c) for c in cams if c in hi.steps[s].rows} for s in range(0, len(hi.steps), 8)]
        depths = {}
        for name, fn in (("reference", _reference_stereo), ("product", stereo.stereo_depth)):
            t = time.perf_counter()
            depths[name] = [fn(imgs, cams, ref) for imgs in places]
            depths[name + "_s"] = (time.perf_counter() - t) / len(places)
        out["stereo_ms"] = {k: round(depths[k + "_s"] * 1e3, 3) for k in ("reference", "product")}
        out["stereo_ratio"] = round(depths["reference_s"] / depths["product_s"], 2)
        out["stereo_identical"] = all(np.array_equal(a, b) for a, b in zip(depths["reference"], depths["product"]))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
