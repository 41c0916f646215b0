"""The map chain's fast proxies under the realism layer (docs/REALISM.md): each idea judged in minutes.

    python studies/nav_real.py knobs --world navworld                     # which knob hides the place
    python studies/nav_real.py slips logs/real/walks                      # a slipped move's views vs a real move's
    python studies/nav_real.py idm logs/real/human logs/real/walks '{}' '{"jitter_px": 0}'
    python studies/nav_real.py align logs/real/human '{}' '{"neighbours": 4}'
    python studies/nav_real.py step0 real.map.npz --realism real --distance 2 --episodes 12
    python studies/nav_real.py ceiling --realism real --seed 1000 --episodes 100
    python studies/nav_real.py goalreg real.map.npz --realism real --episodes 30

* `knobs`: per realism knob alone, how often a person's view of a state is more like the exact view
  of that state than like every neighbour's (a cell, a turn), 150 states, the waist camera.
* `slips`: the cosine of a walk move's two robot views (32x32 mean-centred pixels), slipped moves
  (the logged pose did not change) against real ones.
* `idm`: the walk-trained pixel IDM's labels of the demonstrations against the expert's actions,
  one row per PairLabelConfig override (JSON).
* `align`: places by appearance (learning/nav/mapping/place_links.py) with the expert's labels, scored
  against the logged poses: steps at their state, and within a cell, under the best rigid
  lattice frame; one row per LinkConfig override (JSON; "h0": [...] limits the root headings).
* `step0`: `legnav eval`'s tasks under a realism, the goal hypothesis and the start belief after
  the first view against the truth (within a cell, same heading), and the times.
* `ceiling`: the share of `legnav eval`'s tasks whose goal photo was taken nearer the goal cell than
  any other cell: the most a robot moving on the lattice can stop at the goal, whatever it sees.
* `goalreg`: the goal hypothesis at the goal cell itself and within a cell, with the goal photo
  compared to each candidate's rendered human views plainly and under a search over small camera
  rotations (the photo warped by K R K^-1 over yaw / pitch / roll grids, masked NCC).
* `tolerance`: an eval run's reached / stopped-at-goal counts re-scored from its logged poses at
  other success radii.
Poses are read for scoring only. Each prints JSON lines.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import math
import time

import cv2
import numpy as np

from legnav.learning.data.datasets import StepTable
from legnav.learning.evaluation.evaluate import task_rng
from legnav.learning.nav.mapping import map_build
from legnav.learning.nav.features import PixelFeatures
from legnav.learning.nav.mapping.map_frame import world_frame
from legnav.learning.nav.map_policy import MapPolicy
from legnav.learning.nav.odometry import Odometry
from legnav.learning.nav.mapping.pair_labels import unchanged_views
from legnav.learning.train.pair_net import PairLabelConfig
from legnav.learning.nav.mapping.place_links import LinkConfig, align, appearance_links, link_features, segments
from legnav.learning.nav.place_map import PlaceMap
from legnav.learning.nav.view_model import CameraModel
from legnav.schemas import OWN_SOURCES, Action, Source
from legnav.sim import NavEnv, make_world
from legnav.sim.body import PersonPath
from legnav.sim.realism import parse_realism, person_path
from legnav.sim.render import decode_jpeg


#: The human rig's cameras: (pitch down, field of view) in degrees, as sim/rig.py mounts them.
_CAMERAS = {"head": (25.0, 75.0), "chest": (15.0, 75.0), "waist": (5.0, 75.0)}


def cmd_knobs(a: argparse.Namespace) -> None:
    w = make_world(a.world, image_size=64)
    feats = PixelFeatures(a.size)
    rng = np.random.default_rng(0)
    states = [w.states()[i] for i in rng.choice(len(w.states()), 150, replace=False)]
    free = set(w.states())
    n = w.lattice.n_headings

    def nbrs(s):  # type: ignore[no-untyped-def]
        return [
            t
            for dx in (-1, 0, 1)
            for dy in (-1, 0, 1)
            for dh in (-1, 0, 1)
            if (dx, dy, dh) != (0, 0, 0) and (t := type(s)(s.ix + dx, s.iy + dy, (s.ih + dh) % n)) in free
        ]

    for spec in [
        "exact,noise=3,jpeg_min=70,jpeg_max=95",
        "exact,gain=0.08,white_balance=0.04",
        "exact,light_azimuth=30",
        "exact,light_level=0.15",
        "exact,person_offset=0.03",
        "exact,person_heading=3",
        "exact,sway=1.5",
        "real",
    ]:
        r = parse_realism(spec)
        wins, margins = 0, []
        for k, s in enumerate(states):
            f = feats.encode(decode_jpeg(PersonPath(w, r, 1, ("probe", k)).jpeg(0, s, "waist")))[0]
            same = float(feats.encode(w.render(s, "waist"))[0] @ f)
            other = max(float(feats.encode(w.render(t, "waist"))[0] @ f) for t in nbrs(s))
            wins += same > other
            margins.append(same - other)
        print(
            json.dumps(
                {
                    "spec": spec,
                    "size": a.size,
                    "same_beats_neighbours": round(wins / len(states), 3),
                    "median_margin": round(float(np.median(margins)), 4),
                }
            )
        )


def cmd_slips(a: argparse.Namespace) -> None:
    t = StepTable.load(a.walks, size=32, progress=False)
    va, vb, moved = [], [], []
    for ids in t.episode_steps().values():
        for x, y in zip(ids, ids[1:]):
            rec = t.steps[x].action(OWN_SOURCES)
            if rec is None or rec.blocked or rec.action == Action.STAY:
                continue
            moved.append(np.abs(np.array(t.steps[x].pose) - np.array(t.steps[y].pose)).max() > 1e-6)
            va.append(t.image(x, "robot"))
            vb.append(t.image(y, "robot"))
    sims, mv = unchanged_views(np.stack(va), np.stack(vb)), np.array(moved)
    print(
        json.dumps(
            {
                "pairs": len(mv),
                "slipped": int((~mv).sum()),
                "slipped_cos_p1_p50": np.percentile(sims[~mv], [1, 50]).round(4).tolist() if (~mv).any() else None,
                "moved_cos_p50_p99_max": [round(float(np.percentile(sims[mv], q)), 4) for q in (50, 99, 100)],
            }
        )
    )


def cmd_idm(a: argparse.Namespace) -> None:
    t = StepTable.load([a.human], size=32, progress=False)
    wk = StepTable.load([a.walks], size=32, progress=False)
    cams = [c for c in t.cameras() if c != "robot"]
    place_of, _ = map_build._places(t, cams)
    pairs, given, _ = map_build._transitions(t, place_of, (Source.FLOW,))
    expert = np.array([int(r.action) if (r := t.steps[x].actions.get(Source.EXPERT)) else -1 for x, _ in pairs])
    for st in [json.loads(s) for s in a.sets] or [{}]:
        cfg = PairLabelConfig(**{"steps": 1000, **st})
        info: dict = {}
        t0 = time.process_time()
        acts, _ = map_build._idm_labels(t, wk, pairs, cams, given, cfg, info)
        print(
            json.dumps(
                {
                    **st,
                    "accuracy": round(float((acts == expert).mean()), 4),
                    "flow_accuracy": round(float((given == expert)[given >= 0].mean()), 4),
                    "cpu_s": round(time.process_time() - t0),
                    **info,
                }
            )
        )


def cmd_align(a: argparse.Namespace) -> None:
    t = StepTable.load([a.human], size=32, progress=False)
    w = make_world(a.world, image_size=64)
    odo = Odometry.for_world(a.world)
    n = odo.n_headings
    cams = [c for c in t.cameras() if c != "robot"]
    place_of, first = map_build._places(t, cams)
    pairs, given, _ = map_build._transitions(t, place_of, (Source.EXPERT,))
    true = np.array([[(s := w.nearest_state(*t.steps[i].pose)).ix, s.iy, s.ih] for i in first])
    images = {c: np.stack([t.image(sid, c) for sid in first]) for c in cams}
    eps = {name: k for k, name in enumerate(t.episode_steps())}
    episode = np.array([eps[t.steps[sid].episode] for sid in first])
    label = {pair: int(x) for pair, x in zip(pairs, given)}
    chains = [
        ([int(place_of[i]) for i in ids], [label.get((x, y), -1) for x, y in zip(ids, ids[1:])], [1.0] * (len(ids) - 1))
        for ids in t.episode_steps().values()
    ]
    study_keys = ("h0", "rerank", "rerank_yaw_deg", "rerank_tilt_deg")
    for st in [json.loads(s) for s in a.sets] or [{}]:
        cfg = LinkConfig(**{k: v for k, v in st.items() if k not in study_keys})
        t0 = time.process_time()
        feats = link_features(images, cfg.size)
        segs = segments(chains, cfg)
        if st.get("rerank"):
            links = _reranked_links(feats, episode, cfg, images, {c: _CAMERAS[c] for c in cams}, st)
        else:
            links = appearance_links(feats, episode, cfg)
        runs = [align(len(feats), segs, links, odo, cfg, h0) for h0 in st.get("h0", range(n))]
        coords, placed, _ = max(runs, key=lambda r: r[2])
        best = (0, 0)
        for k in range(0, n, n // 4):  # the lattice's rigid rotations
            ang = 2 * math.pi * k / n
            R = np.array([[round(math.cos(ang)), -round(math.sin(ang))], [round(math.sin(ang)), round(math.cos(ang))]])
            d = coords[:, :2] - true[:, :2] @ R.T
            m = placed & ((coords[:, 2] - true[:, 2]) % n == k)
            if not m.any():
                continue
            off = collections.Counter(map(tuple, d[m].tolist())).most_common(1)[0][0]
            right = int(((d == off).all(1) & m).sum())
            if right > best[0]:
                best = (right, int(((np.abs(d - np.array(off)).max(1) <= 1) & m).sum()))
        a_, b_, _ = links
        print(
            json.dumps(
                {
                    **{k: v for k, v in st.items() if k != "h0"},
                    "steps": len(feats),
                    "links": len(a_),
                    "links_same_state": round(float((true[a_] == true[b_]).all(1).mean()), 3) if len(a_) else 0,
                    "steps_right": round(best[0] / len(feats), 3),
                    "within_a_cell": round(best[1] / len(feats), 3),
                    "placed": round(float(placed.mean()), 3),
                    "cpu_s": round(time.process_time() - t0, 1),
                }
            )
        )


def _reranked_links(
    feats: np.ndarray,
    episode: np.ndarray,
    cfg: LinkConfig,
    images: dict[str, np.ndarray],
    cams: dict[str, tuple[float, float]],
    st: dict,  # type: ignore[type-arg]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each place's `rerank` most similar places (appearance_links) re-scored by
    `rotation_similarity`, the best `cfg.neighbours` of them kept as its links."""
    wide = dataclasses.replace(cfg, neighbours=int(st["rerank"]))
    a, b, _ = appearance_links(feats, episode, wide)
    yaws = tuple(st.get("rerank_yaw_deg", (-6.0, -4.0, -2.0, 0.0, 2.0, 4.0, 6.0)))
    score = rotation_similarity(images, cams, a, b, yaws, tuple(st.get("rerank_tilt_deg", (0.0,))))
    order = np.lexsort((-score, a))  # by place, best re-score first
    a, b, score = a[order], b[order], score[order]
    first = np.r_[0, np.flatnonzero(np.diff(a)) + 1]
    rank = np.arange(len(a)) - np.repeat(first, np.diff(np.r_[first, len(a)]))
    keep = rank < cfg.neighbours
    return a[keep], b[keep], score[keep]


def cmd_step0(a: argparse.Namespace) -> None:
    pmap = PlaceMap.load(a.map)
    w = make_world(pmap.world, image_size=64)
    fr = world_frame(pmap, w)
    t0 = time.perf_counter()
    pol = MapPolicy(pmap)
    build_s = time.perf_counter() - t0
    env = NavEnv(w, a.realism, end_at_goal=False)
    rng = task_rng(a.seed, a.distance)
    g_ok = s_ok = g_at = s_at = 0
    ts, ta = [], []
    for i in range(a.episodes):
        start, goal = w.sample_task(rng, a.distance)
        cam = w.human_cameras[int(rng.integers(len(w.human_cameras)))]
        obs = env.reset(start, goal, goal_camera=cam, key=("eval", a.seed, a.distance, i))
        t0 = time.perf_counter()
        pol.set_goal(env.goal_image)
        ts.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        pol.act(obs)
        ta.append(time.perf_counter() - t0)
        gp = pol.grid.poses[max(pol._goal_states, key=lambda x: x[1])[0]]
        sp = pol.grid.poses[pol.filter.best()]
        for got, truth, which in ((gp, fr.to_map(goal), "g"), (sp, fr.to_map(start), "s")):
            ok = got[2] == truth[2] and np.abs(got[:2] - np.array(truth[:2])).max() <= 1
            at = ok and bool((got[:2] == np.array(truth[:2])).all())
            g_ok += ok and which == "g"
            s_ok += ok and which == "s"
            g_at += at and which == "g"
            s_at += at and which == "s"
    print(
        json.dumps(
            {
                "map": a.map,
                "realism": a.realism,
                "distance": a.distance,
                "episodes": a.episodes,
                "map_right_rigid": round(fr.right, 3),
                "goal_within_a_cell": round(g_ok / a.episodes, 3),
                "start_within_a_cell": round(s_ok / a.episodes, 3),
                "goal_at_its_cell": round(g_at / a.episodes, 3),
                "start_at_its_cell": round(s_at / a.episodes, 3),
                "policy_build_s": round(build_s, 1),
                "set_goal_ms_p50": round(1e3 * float(np.median(ts))),
                "act_ms_p50": round(1e3 * float(np.median(ta))),
            }
        )
    )


def cmd_ceiling(a: argparse.Namespace) -> None:
    """Per distance: the share of eval tasks whose goal photo's person stood nearer the goal cell
    than any other (and within half a turn of its heading)."""
    w = make_world(a.world, image_size=64)
    r = parse_realism(a.realism)
    half = w.lattice.cell_m / 2
    for d in a.distance:
        rng = task_rng(a.seed, d)
        ok = 0
        for i in range(a.episodes):
            w.sample_task(rng, d)
            rng.integers(len(w.human_cameras))  # the goal camera, drawn as legnav eval draws it
            o = person_path(r, 1, "eval", a.seed, d, i, "goal")[0]
            ok += abs(o.dx_m) < half and abs(o.dy_m) < half and abs(o.dyaw_deg) < w.turn_deg / 2
        print(
            json.dumps(
                {
                    "world": a.world,
                    "realism": a.realism,
                    "seed": a.seed,
                    "distance": d,
                    "episodes": a.episodes,
                    "goal_photo_nearest_its_cell": round(ok / a.episodes, 3),
                }
            )
        )


def rotation_warps(
    cam: tuple[float, float], size: int, yaws: tuple[float, ...], tilts: tuple[float, ...]
) -> np.ndarray:
    """(K, 3, 3) pixel maps from a picture taken by camera `cam` (pitch down, field of view; deg)
    on a rig turned by (yaw, pitch, roll) to the picture of the unturned camera: a pure rotation,
    exact at any depth (H = K R0 R1^T K^-1), for every yaw and every (pitch, roll) of `tilts`."""
    pitch, fov = cam
    K = CameraModel(0.0, pitch, fov).intrinsics(size)

    def rot(yaw: float, tilt: float, roll: float) -> np.ndarray:  # world -> camera, rolled about its axis
        cr, sr = math.cos(math.radians(roll)), math.sin(math.radians(roll))
        R = CameraModel(0.0, pitch + tilt, fov).pose(0.0, 0.0, math.radians(yaw))[1]
        return np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1.0]]) @ R

    R0 = rot(0.0, 0.0, 0.0)
    out = [K @ R0 @ rot(y, t, r).T @ np.linalg.inv(K) for y in yaws for t in tilts for r in tilts]
    return np.array(out)


def rotation_similarity(
    images: dict[str, np.ndarray],
    cams: dict[str, tuple[float, float]],
    a: np.ndarray,
    b: np.ndarray,
    yaws: tuple[float, ...],
    tilts: tuple[float, ...],
    chunk: int = 4096,
) -> np.ndarray:
    """(N,) for each pair (a[i], b[i]): the best over the rig's small rotations of the cameras'
    mean normalised cross-correlation of a's pictures, turned, with b's, over the pixels a turn
    keeps. `images`: camera -> (P, S, S, 3) uint8; `cams`: camera -> (pitch, fov) in degrees."""
    best = np.full(len(a), -np.inf)
    names = sorted(images)
    S = next(iter(images.values())).shape[1]
    warps = {c: rotation_warps(cams[c], S, yaws, tilts) for c in names}
    ones = np.ones((S, S), np.float32)
    for k in range(len(warps[names[0]])):
        total = np.zeros(len(a))
        for c in names:
            H = warps[c][k]
            m = cv2.warpPerspective(ones, H, (S, S), flags=cv2.INTER_NEAREST).ravel() > 0.5
            imgs = images[c].astype(np.float32)

            def unit(x: np.ndarray) -> np.ndarray:  # (N, S*S, 3) -> centred over the mask, unit length
                x = x[:, m]
                x = x - x.mean(axis=1, keepdims=True)
                x = x.reshape(len(x), -1)
                return x / (np.linalg.norm(x, axis=1, keepdims=True) + 1e-6)

            turned = unit(np.stack([cv2.warpPerspective(im, H, (S, S)) for im in imgs]).reshape(len(imgs), -1, 3))
            plain = unit(imgs.reshape(len(imgs), -1, 3))
            for s in range(0, len(a), chunk):
                total[s : s + chunk] += np.einsum("nd,nd->n", turned[a[s : s + chunk]], plain[b[s : s + chunk]])
        best = np.maximum(best, total / len(names))
    return best


def _masked_ncc_many(G: np.ndarray, GM: np.ndarray, r: np.ndarray, m: np.ndarray) -> np.ndarray:
    """(K,) NCC of K warped photos G (K, n, 3) with masks GM (K, n) against one render r (n, 3) with
    mask m (n,), channels centred over each pair's common mask; -1 where it covers under 30 %."""
    A = GM * m[None]
    cnt = A.sum(1, keepdims=True) + 1e-9
    gc = (G - (np.einsum("kn,knc->kc", A, G) / cnt)[:, None]) * A[..., None]
    rc = (r[None] - ((A @ r) / cnt)[:, None]) * A[..., None]
    out = (gc * rc).sum((1, 2)) / (np.sqrt((gc * gc).sum((1, 2)) * (rc * rc).sum((1, 2))) + 1e-9)
    out[A.mean(1) < 0.3] = -1.0
    return out


def cmd_goalreg(a: argparse.Namespace) -> None:

    pmap = PlaceMap.load(a.map)
    w = make_world(pmap.world, image_size=64)
    fr = world_frame(pmap, w)
    pol = MapPolicy(pmap)
    r = pol._renders
    if r is None or pol.goal_localiser is None:
        raise SystemExit(f"{a.map}: goalreg needs a map with depth (a view model)")
    env = NavEnv(w, a.realism, end_at_goal=False)
    rng = task_rng(a.seed, a.distance)
    S, cfg = pol.features.size, pol.cfg
    grids = {
        "plain": ([0.0], [0.0]),
        "yaw +-6": ([-6.0, -4.0, -2.0, 0.0, 2.0, 4.0, 6.0], [0.0]),
        "yaw +-6, tilt +-2": ([-6.0, -4.0, -2.0, 0.0, 2.0, 4.0, 6.0], [-2.0, 0.0, 2.0]),
    }
    warps = {
        (g, c): rotation_warps((cam.pitch_deg, cam.fov_deg), S, *grid)
        for g, grid in grids.items()
        for c, cam in enumerate(r.human_cameras)
    }
    hits = collections.Counter()
    for i in range(a.episodes):
        start, goal = w.sample_task(rng, a.distance)
        cam = w.human_cameras[int(rng.integers(len(w.human_cameras)))]
        env.reset(start, goal, goal_camera=cam, key=("eval", a.seed, a.distance, i))
        img = env.goal_image
        truth = np.array(fr.to_map(goal))
        pol.set_goal(img)
        tops = {"policy": pol.grid.poses[max(pol._goal_states, key=lambda x: x[1])[0]]}
        # the candidates MapPolicy._rendered_goal re-scores, each scored here by every grid
        feat = pol.features.encode(img)[0]
        sim = pol.place_similarity(img)
        scores = pol.goal_localiser.candidate_scores(feat)
        ranked = sorted(scores, key=lambda u: -scores[u])[: cfg.goal_render_candidates]
        cands = [int(x) for x in pol.grid.index(np.array(ranked).reshape(-1, 3)) if x >= 0]
        cands += r.poses[np.argsort(-(r.pose_features @ feat))[: cfg.goal_render_nearest]].tolist()
        own = {int(pol.grid.place_state[p]): [int(p)] for p in np.argsort(-sim)[: cfg.goal_render_places]}
        cands = list(dict.fromkeys(cands + list(own)))
        small = cv2.resize(img, (S, S), interpolation=cv2.INTER_AREA).astype(np.float32)
        warped = {}
        for key, Hs in warps.items():
            G = np.stack([cv2.warpPerspective(small, H, (S, S)) for H in Hs]).reshape(len(Hs), -1, 3)
            ones = np.ones((S, S), np.float32)
            M = np.stack([cv2.warpPerspective(ones, H, (S, S), flags=cv2.INTER_NEAREST) for H in Hs])
            warped[key] = (G, (M.reshape(len(Hs), -1) > 0.5).astype(np.float32))
        best = {g: (-2.0, -1) for g in grids}
        for u in cands:
            srcs = own.get(u) or r.sources.get(u)
            if not srcs:
                continue
            cloud = r.model.cloud(srcs)
            for c, hc in enumerate(r.human_cameras):
                view, mask = r.model.render(pol.grid.poses[u], cloud, hc, S)
                if mask.mean() < 0.3:
                    continue
                for g in grids:
                    x = float(
                        _masked_ncc_many(*warped[(g, c)], view.reshape(-1, 3), mask.ravel().astype(np.float32)).max()
                    )
                    best[g] = max(best[g], (x, u))
        tops.update({g: pol.grid.poses[u] for g, (_, u) in best.items() if u >= 0})
        hits["truth among the candidates"] += any((pol.grid.poses[u] == truth).all() for u in cands)
        for name, got in tops.items():
            hits[f"{name}: at its cell"] += bool((got == truth).all())
            hits[f"{name}: within a cell"] += bool(got[2] == truth[2] and np.abs(got[:2] - truth[:2]).max() <= 1)
    print(
        json.dumps(
            {
                "map": a.map,
                "realism": a.realism,
                "seed": a.seed,
                "distance": a.distance,
                "episodes": a.episodes,
                **{k: round(v / a.episodes, 3) for k, v in hits.items()},
            }
        )
    )


def cmd_tolerance(a: argparse.Namespace) -> None:
    """Reached and stopped-at-goal re-scored from eval logs at other success radii (poses are logged)."""
    from pathlib import Path

    from legnav.schemas import topics
    from legnav.log import LogReader, read_steps

    turn = math.radians(a.turn_deg)
    for d in sorted(Path(a.eval_logs).iterdir()):
        rows = []
        for p in sorted(d.glob("*.mcap")):
            with LogReader(p) as r:
                eps = [m for _, m in r.decoded([topics.EPISODE])]
            if len(eps) < 2:
                continue
            steps = read_steps(p)
            gx, gy, gyaw = _pose_of(eps[0], "goal")
            poses = [s.pose for s in steps if s.pose is not None]
            last = steps[-1].action([Source.POLICY]) if steps else None
            stopped = last is not None and last.action == Action.STAY
            rows.append((poses, stopped, (gx, gy, gyaw)))
        out = {"distance": d.name, "episodes": len(rows)}
        for radius in a.radius:

            def near(pose: tuple[float, float, float], g: tuple[float, float, float]) -> bool:
                return (
                    math.hypot(pose[0] - g[0], pose[1] - g[1]) < radius
                    and abs(math.remainder(pose[2] - g[2], 2 * math.pi)) < turn / 2
                )

            reached = sum(any(near(q, g) for q in poses) for poses, _, g in rows)
            stop = sum(st and bool(poses) and near(poses[-1], g) for poses, st, g in rows)
            out[f"reached@{radius:g}m"] = reached
            out[f"stopped@{radius:g}m"] = stop
        print(json.dumps(out))


def _pose_of(ep: object, which: str) -> tuple[float, float, float]:
    """(x, y, yaw) of an /episode message's start or goal pose."""
    msg = getattr(ep, which)  # geometry_msgs/Pose2D
    return float(msg.x), float(msg.y), float(msg.theta)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    q = sub.add_parser("knobs")
    q.add_argument("--world", default="navworld")
    q.add_argument("--size", type=int, default=32)
    q = sub.add_parser("slips")
    q.add_argument("walks", nargs="+")
    q = sub.add_parser("idm")
    q.add_argument("human")
    q.add_argument("walks")
    q.add_argument("sets", nargs="*")
    q = sub.add_parser("align")
    q.add_argument("human")
    q.add_argument("sets", nargs="*")
    q.add_argument("--world", default="navworld")
    q = sub.add_parser("step0")
    q.add_argument("map")
    q.add_argument("--realism", default="real")
    q.add_argument("--distance", type=int, default=2)
    q.add_argument("--episodes", type=int, default=12)
    q.add_argument("--seed", type=int, default=2000)
    q = sub.add_parser("ceiling")
    q.add_argument("--world", default="navworld")
    q.add_argument("--realism", default="real")
    q.add_argument("--distance", type=int, nargs="+", default=[2, 5, 10])
    q.add_argument("--episodes", type=int, default=100)
    q.add_argument("--seed", type=int, default=1000)
    q = sub.add_parser("goalreg")
    q.add_argument("map")
    q.add_argument("--realism", default="real")
    q.add_argument("--distance", type=int, default=2)
    q.add_argument("--episodes", type=int, default=30)
    q.add_argument("--seed", type=int, default=2000)
    q = sub.add_parser("tolerance")
    q.add_argument("eval_logs", help="an eval run's logs/<policy>/ folder (one d?? folder per distance)")
    q.add_argument("--radius", type=float, nargs="+", default=[0.1, 0.2])
    q.add_argument("--turn-deg", type=float, default=30.0)
    a = p.parse_args()
    {
        "knobs": cmd_knobs,
        "slips": cmd_slips,
        "idm": cmd_idm,
        "align": cmd_align,
        "step0": cmd_step0,
        "ceiling": cmd_ceiling,
        "goalreg": cmd_goalreg,
        "tolerance": cmd_tolerance,
    }[a.cmd](a)


if __name__ == "__main__":
    main()
