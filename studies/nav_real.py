"""The map chain's fast proxies under the realism layer (docs/REALISM.md): each idea judged in minutes.

    python studies/nav_real.py knobs --world navworld                     # which knob hides the place
    python studies/nav_real.py slips logs/real/walks                      # a slipped move's views vs a real move's
    python studies/nav_real.py idm logs/real/human logs/real/walks '{}' '{"jitter_px": 0}'
    python studies/nav_real.py align logs/real/human '{}' '{"neighbours": 4}'
    python studies/nav_real.py step0 real.map.npz --realism real --distance 2 --episodes 12

* `knobs`: per realism knob alone, how often a person's view of a state is more like the exact view
  of that state than like every neighbour's (a cell, a turn), 150 states, the waist camera.
* `slips`: the cosine of a walk move's two robot views (32x32 mean-centred pixels), slipped moves
  (the logged pose did not change) against real ones.
* `idm`: the walk-trained pixel IDM's labels of the demonstrations against the expert's actions,
  one row per PairLabelConfig override (JSON).
* `align`: places by appearance (learning/nav/place_links.py) with the expert's labels, scored
  against the logged poses: steps at their state, and within a cell, under the best rigid
  lattice frame; one row per LinkConfig override (JSON; "h0": [...] limits the root headings).
* `step0`: `legnav eval`'s tasks under a realism, the goal hypothesis and the start belief after
  the first view against the truth (within a cell, same heading), and the times.
* `tolerance`: an eval run's reached / stopped-at-goal counts re-scored from its logged poses at
  other success radii.
Poses are read for scoring only. Each prints JSON lines.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import time

import numpy as np

from legnav.learning.data.datasets import StepTable
from legnav.learning.evaluation.evaluate import task_rng
from legnav.learning.nav import map_build
from legnav.learning.nav.features import PixelFeatures
from legnav.learning.nav.map_frame import world_frame
from legnav.learning.nav.map_policy import MapPolicy
from legnav.learning.nav.odometry import Odometry
from legnav.learning.nav.pair_labels import PairLabelConfig, unchanged_views
from legnav.learning.nav.place_links import LinkConfig, align, appearance_links, link_features, segments
from legnav.learning.nav.place_map import PlaceMap
from legnav.schemas import OWN_SOURCES, Action, Source
from legnav.sim import NavEnv, make_world
from legnav.sim.body import PersonPath
from legnav.sim.realism import parse_realism
from legnav.sim.render import decode_jpeg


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
    for st in [json.loads(s) for s in a.sets] or [{}]:
        cfg = LinkConfig(**{k: v for k, v in st.items() if k != "h0"})
        t0 = time.process_time()
        feats = link_features(images, cfg.size)
        segs = segments(chains, cfg)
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


def cmd_step0(a: argparse.Namespace) -> None:
    pmap = PlaceMap.load(a.map)
    w = make_world(pmap.world, image_size=64)
    fr = world_frame(pmap, w)
    t0 = time.perf_counter()
    pol = MapPolicy(pmap)
    build_s = time.perf_counter() - t0
    env = NavEnv(w, a.realism, end_at_goal=False)
    rng = task_rng(a.seed, a.distance)
    g_ok = s_ok = 0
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
            g_ok += ok and which == "g"
            s_ok += ok and which == "s"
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
                "policy_build_s": round(build_s, 1),
                "set_goal_ms_p50": round(1e3 * float(np.median(ts))),
                "act_ms_p50": round(1e3 * float(np.median(ta))),
            }
        )
    )


def cmd_tolerance(a: argparse.Namespace) -> None:
    """Reached and stopped-at-goal re-scored from eval logs at other success radii (poses are logged)."""
    from pathlib import Path

    from legnav.schemas import topics
    from legnav.schemas.log import LogReader, read_steps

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
        "tolerance": cmd_tolerance,
    }[a.cmd](a)


if __name__ == "__main__":
    main()
