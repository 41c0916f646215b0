"""The map chain's fast proxies: how right a map is, and where the map policy loses episodes.

    python studies/nav_map.py accuracy logs/navworld/human --labels expert
    python studies/nav_map.py noise logs/navworld/human --rates 0.01,0.05,0.1
    python studies/nav_map.py diagnose navworld.map.npz --distance 5 --episodes 40 --seed 2000
    python studies/nav_map.py diagnose navworld.map.npz --distance 2 --seed 2000 3000 --set rendered_prior=0.3
    python studies/nav_map.py bridges old.map.npz -o checked.map.npz

* `accuracy`: builds a map from the logs' labels (or `--walks` for the walk-trained IDM) and
  scores it against the logs' poses: the fraction of places at their true lattice state under
  the best rigid map->world frame (diagnostics only: the build never reads a pose).
* `noise`: the same with the EXPERT labels corrupted at random at each rate, and the votes
  weighted by the label's odds or by its probability.
* `diagnose`: runs `legnav eval`'s tasks with the map policy and says, per episode, whether the
  goal was a mapped place, whether the policy's goal hypothesis and its start belief were the
  true ones, and whether it succeeded.
* `bridges`: the map build's bridge check (map_verify.py) on a map built without it, and how
  many places are right before and after.
Each prints one JSON line per row.
"""

from __future__ import annotations

import argparse
import collections
import json
import time
from pathlib import Path

import numpy as np

from legnav.learning.data.datasets import StepTable
from legnav.learning.evaluation.evaluate import task_rng
from legnav.learning.nav.mapping import map_build
from legnav.learning.nav.mapping.map_build import MAP_FRAME_SIZE, build_place_map, parse_label_sources
from legnav.learning.nav.mapping.map_frame import world_frame
from legnav.learning.nav.mapping.map_verify import BridgeVerifier
from legnav.learning.nav.map_policy import MapPolicy, MapPolicyConfig
from legnav.learning.nav.place_map import PlaceMap
from legnav.learning.nav.view_model import CameraModel
from legnav.log.steps import ActionRecord
from legnav.schemas import Action, Source
from legnav.sim import NavEnv, make_world


def cmd_accuracy(a: argparse.Namespace) -> None:
    table = StepTable.load(a.logs, size=MAP_FRAME_SIZE, progress=False)
    walks = StepTable.load(a.walks, size=MAP_FRAME_SIZE, progress=False) if a.walks else None
    world = make_world(a.world, image_size=64)
    t0 = time.process_time()
    pmap = build_place_map(
        table, world=a.world, labels=parse_label_sources(a.labels.split(",")) if a.labels else (), walks=walks
    )
    right = world_frame(pmap, world).right
    print(
        json.dumps(
            {
                "labels": a.labels,
                "walks": bool(a.walks),
                "places_right": round(right, 4),
                "cpu_s": round(time.process_time() - t0, 1),
                **pmap.info,
            }
        )
    )


def cmd_noise(a: argparse.Namespace) -> None:
    table = StepTable.load(a.logs, size=MAP_FRAME_SIZE, progress=False)
    world = make_world(a.world, image_size=64)
    rng = np.random.default_rng(a.seed)
    odds = map_build._edges
    for rate in (float(r) for r in a.rates.split(",")):
        for s in table.steps:
            e = s.actions.get(Source.EXPERT)
            if e is None:
                continue
            act = e.action
            if rng.random() < rate:
                act = Action(int(rng.choice([x for x in range(4) if x != int(e.action)])))
            s.actions[Source.IDM] = ActionRecord(act, Source.IDM, 1.0, False, e.stamp_ns, e.log_time_ns)
        for weights in ("odds", "p"):
            if weights == "p":
                map_build._edges = lambda pq, acts, conf: [
                    (int(p), int(x), int(q), float(w)) for (p, q), x, w in zip(pq, acts, conf)
                ]
            pmap = build_place_map(table, world=a.world, labels=(Source.IDM,))
            map_build._edges = odds
            right = world_frame(pmap, world).right
            print(
                json.dumps(
                    {
                        "noise": rate,
                        "weights": weights,
                        "places_right": round(right, 4),
                        "consistent": pmap.info["consistent"],
                        "labelled": pmap.info["labelled"],
                    }
                )
            )


def cmd_diagnose(a: argparse.Namespace) -> None:
    cfg = _policy_config(a.set)  # a bad --set fails before the map loads
    pmap = PlaceMap.load(a.map)
    world = make_world(pmap.world, image_size=64)
    policy = MapPolicy(pmap, cfg)
    pooled: collections.Counter[str] = collections.Counter()
    for seed in a.seed:
        C, failed = _diagnose_seed(policy, world, seed, a.distance, a.episodes)
        pooled.update(C)
        _print_row(policy, a, str(seed), C, a.episodes, failed)
    if len(a.seed) > 1:
        _print_row(policy, a, "+".join(map(str, a.seed)), pooled, a.episodes * len(a.seed), None)


def _diagnose_seed(
    policy: MapPolicy, world, seed: int, distance: int, episodes: int
) -> tuple[collections.Counter[str], list[int]]:
    """One task seed's episodes (the harness's own task stream, learning/evaluation/evaluate.py):
    counts, and the indices of the episodes that failed."""
    pmap, g = policy.map, policy.grid
    to_map = world_frame(pmap, world).to_map
    mapped = set(map(tuple, pmap.coords.tolist()))
    rng = task_rng(seed, distance)
    cams = list(world.human_cameras)
    C: collections.Counter[str] = collections.Counter()
    failed = []
    for k in range(episodes):
        start, goal = world.sample_task(rng, distance)
        cam = cams[int(rng.integers(len(cams)))]
        env = NavEnv(world)
        obs = env.reset(start, goal, goal_camera=cam)
        policy.set_goal(env.goal_image)
        goal_i = int(g.index(np.array([to_map(goal)]))[0])
        top_goal = max(policy._goal_states, key=lambda t: t[1])[0]
        C["goal_mapped"] += to_map(goal) in mapped
        C["goal_right"] += top_goal == goal_i
        C["start_mapped"] += to_map(start) in mapped
        first, start_right = True, False
        while not env.done:
            d = policy.act(obs)
            if first:
                start_right = policy.filter.best() == int(g.index(np.array([to_map(env.state)]))[0])
                C["start_right"] += start_right
                first = False
            env.act(d.action)
            obs = env.observe()
        C["success"] += env.success
        if not env.success:  # where the failures come from, first cause first
            failed.append(k)
            unmapped = to_map(start) not in mapped
            why = (
                "goal_wrong"
                if top_goal != goal_i
                else "start_wrong" + ("_unmapped" if unmapped else "_mapped")
                if not start_right
                else "other"
            )
            C["fail_" + why] += 1
    return C, failed


def _print_row(
    policy: MapPolicy, a: argparse.Namespace, seed: str, C: collections.Counter[str], n: int, failed: list[int] | None
) -> None:
    lat = np.array(policy.latencies_s) * 1000
    print(
        json.dumps(
            {
                "map": a.map,
                "distance": a.distance,
                "seed": seed,
                "episodes": n,
                **{key: round(v / n, 3) for key, v in sorted(C.items())},
                "act_ms_p50": round(float(np.percentile(lat, 50)), 1),
                "act_ms_p99": round(float(np.percentile(lat, 99)), 1),
                **({"failed": failed} if failed is not None else {}),
            }
        ),
        flush=True,
    )


def cmd_bridges(a: argparse.Namespace) -> None:
    if a.output and Path(a.output).resolve() == Path(a.map).resolve():
        raise SystemExit(f"-o {a.output}: that is the input map; write the checked map elsewhere")
    pmap = PlaceMap.load(a.map)
    if pmap.depth is None or pmap.colour is None:
        raise SystemExit(f"{a.map}: the map has no depth to check its bridges by")
    world = make_world(pmap.world, image_size=64)
    before = world_frame(pmap, world).right
    t0 = time.process_time()
    ref = pmap.info["view_reference"]
    c = pmap.cameras.index(ref)
    v = BridgeVerifier(
        pmap.coords,
        pmap.edges,
        pmap.depth,
        pmap.colour,
        CameraModel(*pmap.info["camera_models"][ref]),
        pmap.features[:, c],
        pmap.odometry,
    )
    pmap.coords = v.run()
    print(
        json.dumps(
            {
                "map": a.map,
                "bridges": v.checked,
                "moved": len(v.changed),
                "places_moved": v.places_moved,
                "places_right_before": round(before, 4),
                "places_right": round(world_frame(pmap, world).right, 4),
                "cpu_s": round(time.process_time() - t0, 1),
            }
        )
    )
    if a.output:
        pmap.save(a.output)


def _policy_config(settings: list[str]) -> MapPolicyConfig:
    """MapPolicyConfig from `key=value` strings; `filter.key=value` sets the filter's."""
    cfg = MapPolicyConfig()
    for item in settings:
        key, _, text = item.partition("=")
        target, name = (cfg.filter, key[len("filter.") :]) if key.startswith("filter.") else (cfg, key)
        if not hasattr(target, name):
            raise SystemExit(f"--set {item}: no setting {key!r}")
        kind = type(getattr(target, name))
        setattr(target, name, kind(text == "1" or text.lower() == "true") if kind is bool else kind(text))
    return cfg


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("accuracy")
    p.add_argument("logs", nargs="+")
    p.add_argument("--labels", default="expert")
    p.add_argument("--walks", nargs="+")
    p.add_argument("--world", default="navworld")
    p = sub.add_parser("noise")
    p.add_argument("logs", nargs="+")
    p.add_argument("--rates", default="0.01,0.03,0.05,0.1")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--world", default="navworld")
    p = sub.add_parser("diagnose")
    p.add_argument("map")
    p.add_argument("--distance", type=int, default=5)
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--seed", type=int, nargs="+", default=[2000], help="task seeds, each run in turn and then pooled")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a MapPolicyConfig setting (filter.KEY for the filter's), e.g. rendered_prior=0.3",
    )
    p = sub.add_parser("bridges")
    p.add_argument("map")
    p.add_argument("-o", "--output", help="save the checked map here (never over the input)")
    a = ap.parse_args()
    {"accuracy": cmd_accuracy, "noise": cmd_noise, "diagnose": cmd_diagnose, "bridges": cmd_bridges}[a.cmd](a)


if __name__ == "__main__":
    main()
