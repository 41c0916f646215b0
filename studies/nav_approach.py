"""Continuous poses for the last metre (learning/nav/arrival.py, registration.py): fast proxies.

    python studies/nav_approach.py map demo/models/map_500.npz
    python studies/nav_approach.py goal demo/models/map_500.npz --realism real --episodes 40 --seed 2000
    python studies/nav_approach.py steps demo/models/map_500.npz --realism real --distance 2 --episodes 20 --seed 2000

* `map`: the map's pose error after one global alignment: every place's lattice pose (metres, radians) against
  where its picture was really taken, under the best rigid transform (2-D Procrustes over the places);
  median and 90th percentile in cm and degrees.
* `goal`: the goal photo's pose error. The goal photo is registered against the keyframes near the goal
  hypotheses (`GoalFix`); its pose relative to the best keyframe against the truth (the keyframe's and the
  photo's true poses), beside the lattice goal hypothesis' own error under the map's alignment.
* `steps`: evaluation episodes with the map policy; at every step where registration placed the goal in the
  robot's frame, that offset against the truth (the photo's true pose in the robot's true frame), and the
  episodes' verdicts under the photo-pose protocol.

Poses are read only to score. Each prints one JSON line.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time

import numpy as np

from legnav.learning.evaluation.evaluate import EvalConfig, run_episode, task_rng
from legnav.learning.nav.arrival import ApproachConfig
from legnav.learning.nav.map_policy import MapPolicy, MapPolicyConfig
from legnav.learning.nav.place_map import PlaceMap
from legnav.learning.nav.registration import RegistrationConfig, compose, relative
from legnav.sim import NavEnv, make_world
from legnav.sim.realism import parse_realism


def _pct(x: np.ndarray, q: float) -> float:
    return float(np.percentile(x, q)) if len(x) else float("nan")


def _rigid(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R, t minimising |R src + t - dst| (2-D Procrustes, rows are points)."""
    ms, md = src.mean(0), dst.mean(0)
    U, _, Vt = np.linalg.svd((src - ms).T @ (dst - md))
    R = (U @ Vt).T
    if np.linalg.det(R) < 0:
        Vt[-1] *= -1
        R = (U @ Vt).T
    return R, md - R @ ms


def place_metric(pmap: PlaceMap) -> np.ndarray:
    odo = pmap.odometry
    return np.array([odo.metric(c) for c in pmap.coords])


def map_alignment(pmap: PlaceMap) -> tuple[np.ndarray, np.ndarray, float]:
    """R, t and the heading offset taking map-frame metric poses to world poses (robust: two passes)."""
    assert pmap.true_poses is not None
    m, t = place_metric(pmap), pmap.true_poses
    keep = np.ones(len(m), bool)
    for _ in range(2):
        R, off = _rigid(m[keep, :2], t[keep, :2])
        err = np.linalg.norm(m[:, :2] @ R.T + off - t[:, :2], axis=1)
        keep = err < max(np.percentile(err, 80), 0.05)
    rot = math.atan2(R[1, 0], R[0, 0])
    return R, off, rot


def cmd_map(a: argparse.Namespace) -> None:
    pmap = PlaceMap.load(a.map)
    R, off, rot = map_alignment(pmap)
    m, t = place_metric(pmap), pmap.true_poses
    assert t is not None
    e = np.linalg.norm(m[:, :2] @ R.T + off - t[:, :2], axis=1) * 100
    eh = np.abs(np.degrees(np.remainder(m[:, 2] + rot - t[:, 2] + np.pi, 2 * np.pi) - np.pi))
    print(
        json.dumps(
            {
                "study": "map",
                "map": a.map,
                "places": len(pmap),
                "pos_cm_p50": round(_pct(e, 50), 1),
                "pos_cm_p90": round(_pct(e, 90), 1),
                "yaw_deg_p50": round(_pct(eh, 50), 1),
                "yaw_deg_p90": round(_pct(eh, 90), 1),
                "within_10cm_15deg": round(float(np.mean((e < 10) & (eh < 15))), 3),
            }
        )
    )


def cmd_goal(a: argparse.Namespace) -> None:
    pmap = PlaceMap.load(a.map)
    assert pmap.true_poses is not None
    w = make_world(pmap.world, image_size=64)
    pol = MapPolicy(pmap, policy_config(a.config))
    if pol.fix is None:
        raise SystemExit(f"{a.map}: the goal study needs a map with depth")
    R, off, rot = map_alignment(pmap)
    env = NavEnv(w, a.realism, end_at_goal=False)
    errs, lat_errs, ms, none = [], [], [], 0
    for d in a.distance:
        rng = task_rng(a.seed, d)
        for i in range(a.episodes):
            start, goal = w.sample_task(rng, d)
            cam = w.human_cameras[int(rng.integers(len(w.human_cameras)))]
            env.reset(start, goal, goal_camera=cam, key=("eval", a.seed, d, i))
            t0 = time.perf_counter()
            pol.set_goal(env.goal_image)
            ms.append(1e3 * (time.perf_counter() - t0))
            truth = env.goal_pose
            top = pol.grid.poses[max(pol._goal_states, key=lambda x: x[1])[0]]
            gm = pmap.odometry.metric(top)
            gw = R @ np.array(gm[:2]) + off
            lat_errs.append(
                (
                    100 * math.hypot(gw[0] - truth[0], gw[1] - truth[1]),
                    abs(math.degrees(math.remainder(gm[2] + rot - truth[2], 2 * math.pi))),
                )
            )
            if not pol.fix.goal:
                none += 1
                continue
            place, reg = pol.fix.goal[0]
            kf_true = tuple(float(v) for v in pmap.true_poses[place])
            rel_truth = relative(kf_true, truth)  # type: ignore[arg-type]
            est = compose(kf_true, reg.pose)  # type: ignore[arg-type]
            errs.append(
                (
                    100 * math.hypot(est[0] - truth[0], est[1] - truth[1]),
                    abs(math.degrees(math.remainder(reg.dyaw_rad - rel_truth[2], 2 * math.pi))),
                )
            )
    e, le = np.array(errs).reshape(-1, 2), np.array(lat_errs).reshape(-1, 2)
    n = len(le)
    print(
        json.dumps(
            {
                "study": "goal",
                "map": a.map,
                "realism": a.realism,
                "seed": a.seed,
                "goals": n,
                "registered": round(len(e) / n, 3),
                "reg_pos_cm_p50": round(_pct(e[:, 0], 50), 1),
                "reg_pos_cm_p90": round(_pct(e[:, 0], 90), 1),
                "reg_yaw_deg_p50": round(_pct(e[:, 1], 50), 2),
                "reg_yaw_deg_p90": round(_pct(e[:, 1], 90), 2),
                "reg_within_10cm_7deg": round(float(np.mean((e[:, 0] < 10) & (e[:, 1] < 7))) * len(e) / n, 3),
                "lattice_pos_cm_p50": round(_pct(le[:, 0], 50), 1),
                "lattice_pos_cm_p90": round(_pct(le[:, 0], 90), 1),
                "lattice_within_10cm_7deg": round(float(np.mean((le[:, 0] < 10) & (le[:, 1] < 7))), 3),
                "set_goal_ms_p50": round(_pct(np.array(ms), 50)),
            }
        )
    )


def policy_config(text: str) -> MapPolicyConfig:
    """MapPolicyConfig overrides as JSON: {"arrive_belief": 0.6, "approach": null | {ApproachConfig fields}}."""
    over = json.loads(text or "{}")
    if "approach" in over and over["approach"] is not None:
        app = dict(over["approach"])
        if "registration" in app:
            app["registration"] = dataclasses.replace(RegistrationConfig(), **app["registration"])
        over["approach"] = dataclasses.replace(ApproachConfig(), **app)
    return dataclasses.replace(MapPolicyConfig(), **over)


def cmd_steps(a: argparse.Namespace) -> None:
    pmap = PlaceMap.load(a.map)
    w = make_world(pmap.world, image_size=64)
    pol = MapPolicy(pmap, policy_config(a.config))
    cfg = EvalConfig(distances=(a.distance,), episodes=a.episodes, seed=a.seed, realism=parse_realism(a.realism))
    env = NavEnv(w, cfg.realism, end_at_goal=False)
    rng = task_rng(a.seed, a.distance)
    cams = tuple(w.human_cameras)
    rows, verdicts, lat = [], [], []
    inner_act = pol.act

    def act(obs):  # type: ignore[no-untyped-def]
        dec = inner_act(obs)
        o = pol.last_offset
        if o is not None:
            truth = relative(env.pose, env.goal_pose)
            rows.append(
                (
                    100 * math.hypot(o.x_m - truth[0], o.y_m - truth[1]),
                    abs(math.degrees(math.remainder(o.yaw_rad - truth[2], 2 * math.pi))),
                    100 * math.hypot(truth[0], truth[1]),
                )
            )
        return dec

    pol.act = act  # type: ignore[method-assign]
    for i in range(a.episodes):
        start, goal = w.sample_task(rng, a.distance)
        cam = cams[int(rng.integers(len(cams)))]
        res, _ = run_episode(
            w,
            env,
            pol,
            start=start,
            goal=goal,
            distance=a.distance,
            index=i,
            goal_camera=cam,
            cfg=cfg,
            name="map",
            log_path=None,
        )
        verdicts.append((res.success, res.stopped_at_goal, res.stopped, res.stopped_at_goal_state))
        lat += res.latency_s
    e = np.array(rows).reshape(-1, 3)
    v = np.array(verdicts)
    near = e[:, 2] < 40
    print(
        json.dumps(
            {
                "study": "steps",
                "map": a.map,
                "config": a.config,
                "realism": a.realism,
                "seed": a.seed,
                "distance": a.distance,
                "episodes": a.episodes,
                "registered_steps": len(e),
                "offset_err_cm_p50": round(_pct(e[:, 0], 50), 1),
                "offset_err_cm_p90": round(_pct(e[:, 0], 90), 1),
                "offset_err_deg_p50": round(_pct(e[:, 1], 50), 2),
                "offset_err_deg_p90": round(_pct(e[:, 1], 90), 2),
                "near_goal_steps": int(near.sum()),
                "near_offset_err_cm_p90": round(_pct(e[near, 0], 90), 1),
                "reached": int(v[:, 0].sum()),
                "stopped_at_goal": int(v[:, 1].sum()),
                "stopped": int(v[:, 2].sum()),
                "stopped_at_goal_state": int(v[:, 3].sum()),
                "act_ms_p50": round(1e3 * _pct(np.array(lat), 50)),
                "act_ms_p99": round(1e3 * _pct(np.array(lat), 99)),
            }
        )
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    q = sub.add_parser("map", help="the map's pose error after one global alignment")
    q.add_argument("map")
    for name, helptext in (("goal", "the goal photo's pose error"), ("steps", "the per-step offset error")):
        q = sub.add_parser(name, help=helptext)
        q.add_argument("map")
        q.add_argument("--realism", default="real")
        q.add_argument("--episodes", type=int, default=20)
        q.add_argument("--seed", type=int, default=2000, help="task seed (validation: 2000; report: 1000)")
        if name == "goal":
            q.add_argument("--distance", type=int, nargs="+", default=[2, 5])
        else:
            q.add_argument("--distance", type=int, default=2)
        q.add_argument("--config", default="{}", help="MapPolicyConfig overrides, JSON")
    a = p.parse_args()
    {"map": cmd_map, "goal": cmd_goal, "steps": cmd_steps}[a.cmd](a)


if __name__ == "__main__":
    main()
