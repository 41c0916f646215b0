"""A metric place map from logs: human demonstrations dead-reckoned through their labels.

    >>> table = StepTable.load(["logs/navworld/human"], size=32)
    >>> pmap = build_place_map(table, world="navworld", labels=(Source.FLOW,), walks=walk_table)
    >>> pmap.save("navworld.map.npz"); PlaceMap.load("navworld.map.npz")

How it is made, with no pose from the logs:

1. **Places.** Steps whose human views are the same images (every camera) are one
   place: a person who walks through the same spot twice sees the same thing. In
   the sim the same state renders the same pixels, so this merge is exact; it is the
   one place-recognition step that compares views of one camera with each other.
2. **Transitions.** Consecutive steps of an episode, joined by the step's action
   (a label: GUI, IDM or FLOW, or an action the log records itself).
3. **Coordinates.** Every place gets a lattice pose (ix, iy, ih) in one map frame by
   growing from a well-connected root: each transition from a placed place votes,
   through the robot's odometry (odometry.py), for the pose of the next one, and the
   unplaced place with the strongest agreeing votes is placed first. A wrong label
   is one vote against the many of the other paths through the same places, so it
   is outvoted and its transition marked inconsistent instead of bending the map.
   Odometry depends on the absolute heading (the cell grid's diagonals), so each
   root heading is tried and the one whose map agrees with most transitions is kept.
4. **Bridges checked by views.** With depth (view_model.py), a part of the map that hangs on
   one transition, which no other path can outvote, is re-placed where its pictures fit
   the views rendered from the places around it (map_verify.py).

The map keeps, per place, the views' features for localisation (features.py) and the
transitions it was built from; `legnav map show` draws it in rerun.
"""

from __future__ import annotations

import heapq
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

import numpy as np

from ....progress import progress_bar
from ....errors import UsageError
from ....schemas import OWN_SOURCES, Action, Source
from ...data.datasets import StepTable
from ..features import PixelFeatures
from ..odometry import Odometry
from ...train.pair_net import PairLabelConfig, train_pair_net
from .pair_labels import predict_moves, transition_views, unchanged_views
from .map_verify import BridgeVerifier
from .place_links import LinkConfig, align, appearance_links, link_features, segments
from ..place_map import PlaceMap
from ..view_model import CameraModel
from .stereo import VIEW_SIZE, stereo_depth


LABEL_SOURCES = {
    "gui": Source.GUI,
    "idm": Source.IDM,
    "flow": Source.FLOW,
    "expert": Source.EXPERT,
    "teleop": Source.TELEOP,
    "policy": Source.POLICY,
}


#: Frames are decoded at this size to build a map (`StepTable.load(..., size=MAP_FRAME_SIZE)`):
#: the pair IDM (pair_labels.PairNet) takes 32x32 views and the pixel features are 32x32.
MAP_FRAME_SIZE = 32


def parse_label_sources(names: Sequence[str]) -> tuple[Source, ...]:
    out = []
    for n in names:
        if n.lower() not in LABEL_SOURCES:
            raise UsageError(f"--labels: unknown source {n!r} (choose from {', '.join(LABEL_SOURCES)})")
        out.append(LABEL_SOURCES[n.lower()])
    return tuple(out)


def build_place_map(
    table: Any,
    *,
    world: str,
    labels: Sequence[Source] = (),
    walks: Any = None,
    cameras: Sequence[str] | None = None,
    features: PixelFeatures | None = None,
    idm: PairLabelConfig | None = None,
    view_model: bool = True,
    links: LinkConfig | None = None,
) -> PlaceMap:
    """The map of a StepTable's human-camera steps (see the module docstring).

    `labels`: label sources to read from the logs (first found wins). `walks`: a StepTable
    of robot walks; when given, the transitions are labelled by pair_labels' IDM trained on
    them (refined on the human pairs where it agrees with `labels`), else by `labels`.
    `view_model`: also keep each place's depth from the rig's stereo (view_model.py), when the
    logs' rig has two or more cameras at different heights. `links`: how places are linked by
    appearance where identical views do not tie the demonstrations together (place_links.py)."""
    feats = features or PixelFeatures()
    cams = list(cameras) if cameras else [c for c in table.cameras() if c != "robot"]
    if not cams:
        raise UsageError("the logs hold no human-camera frames to build a map from")
    odo = Odometry.for_world(world)
    steps = table.steps
    place_of, first_step = _places(table, cams)
    P = len(first_step)
    if P == 0:
        raise UsageError("the logs hold no steps with human-camera frames")
    pairs, given, weights = _transitions(table, place_of, labels)
    if not pairs:
        raise UsageError("the logs hold no consecutive steps with human-camera frames")
    info: dict[str, Any] = {"labels": [s.name for s in labels], "transitions": len(pairs)}
    if walks is not None:
        actions, weights = _idm_labels(table, walks, pairs, cams, given, idm, info)
    else:
        if (given < 0).all():
            names = ", ".join(s.name for s in labels) or "no"
            raise UsageError(
                f"the logs have {names} labels and no --walks were given: label them first "
                "(legnav label ...) or give the robot walks to train the IDM on"
            )
        actions = given
    labelled = np.flatnonzero(actions >= 0)
    pairs = [pairs[i] for i in labelled]
    actions, weights = actions[labelled], weights[labelled]
    pq = np.array([(place_of[a], place_of[b]) for a, b in pairs], dtype=np.int64).reshape(-1, 2)
    if _largest_part(P, pq) < 0.5 * P:  # identical views do not tie the demonstrations together
        place_of, first_step, coords, placed = _place_by_appearance(
            table, cams, place_of, first_step, pairs, actions, weights, odo, links, info
        )
        P = len(first_step)
        pq = np.array([(place_of[a], place_of[b]) for a, b in pairs], dtype=np.int64).reshape(-1, 2)
        both = np.flatnonzero((pq >= 0).all(axis=1))  # transitions between placed steps
        pairs, actions, weights, pq = [pairs[i] for i in both], actions[both], weights[both], pq[both]
        consistent = _consistent(_edges(pq, actions, weights), coords, placed, odo)
    else:
        info["places_by"] = "identical views"
        coords, placed, consistent = _place(P, _edges(pq, actions, weights), odo)
    expert = np.array([int(r.action) if (r := steps[a].actions.get(Source.EXPERT)) else -1 for a, _ in pairs])
    if (expert >= 0).any():  # diagnostics only: how right the labels were
        info["label_accuracy_vs_expert"] = round(float((actions == expert)[expert >= 0].mean()), 4)
    keep = np.flatnonzero(placed)
    remap = np.full(P, -1, dtype=np.int64)
    remap[keep] = np.arange(len(keep))
    edges = np.array(
        [(remap[p], a, remap[q], int(ok)) for (p, q), a, ok in zip(pq, actions, consistent) if placed[p] and placed[q]],
        dtype=np.int64,
    ).reshape(-1, 4)
    F = np.zeros((len(keep), len(cams), feats.dim), np.float32)
    has = np.zeros((len(keep), len(cams)), bool)
    for c, cam in enumerate(cams):
        rows = [j for j, p in enumerate(keep) if cam in steps[first_step[p]].rows]
        if rows:
            has[rows, c] = True
            F[rows, c] = feats.encode(np.stack([table.image(first_step[keep[j]], cam) for j in rows]))
    true = None
    if all(steps[first_step[p]].pose is not None for p in keep):
        true = np.array([steps[first_step[p]].pose for p in keep], dtype=np.float64)
    rig = {c.name: c for meta in table.metadata if meta for c in meta.rig if c.name in cams}  # the logs' cameras
    heights = {name: c.height_m for name, c in rig.items()}
    depth = colour = None
    coords = coords[keep]
    if view_model:
        depth, colour = _place_depth(table, [first_step[p] for p in keep], rig, info)
    if depth is not None and colour is not None:
        coords, edges = _check_bridges(coords, edges, depth, colour, F, cams, odo, info)
    info.update(
        {
            "camera_heights_m": heights,
            "steps": int((place_of >= 0).sum()),
            "places": int(P),
            "placed": int(len(keep)),
            "labelled": len(pairs),
            "consistent": int(edges[:, 3].sum()),
            "episodes": len(table.episode_steps()),
            "logs": len(table.logs),
        }
    )
    return PlaceMap(
        world=world,
        cameras=cams,
        coords=coords,
        features=F,
        has_view=has,
        edges=edges,
        feature_spec=feats.spec(),
        info=info,
        true_poses=true,
        depth=depth,
        colour=colour,
    )


def _place_depth(
    table: Any, steps: list[int], rig: dict[str, Any], info: dict[str, Any]
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Each place's depth and reference picture at VIEW_SIZE (the step's frames decoded again at
    that size); (None, None) when the logs' rig has no two cameras at different heights."""
    models = {name: CameraModel(c.height_m, c.pitch_deg, c.fov_deg or 75.0) for name, c in rig.items()}
    info["camera_models"] = {c: [m.height_m, m.pitch_deg, m.fov_deg] for c, m in models.items()}
    if len({m.height_m for m in models.values()}) < 2:
        return None, None
    ref = min(models, key=lambda c: models[c].height_m)
    hi = table if table.size == VIEW_SIZE else StepTable.load(table.logs, size=VIEW_SIZE, progress=False)
    if len(hi.steps) != len(table.steps):
        raise UsageError("the logs changed while the map was built")
    S = VIEW_SIZE
    depth = np.zeros((len(steps), S * S), np.float16)
    colour = np.zeros((len(steps), S * S, 3), np.uint8)
    for j, sid in enumerate(
        progress_bar(steps, desc="place depth", unit="place", leave=False, disable=len(steps) < 200)
    ):
        present = [c for c in models if c in hi.steps[sid].rows]
        if ref not in present or len(present) < 2:
            continue
        imgs = {c: hi.image(sid, c) for c in present}
        depth[j] = stereo_depth(imgs, {c: models[c] for c in present}, ref)
        colour[j] = imgs[ref].reshape(-1, 3)
    info["view_reference"] = ref
    return depth, colour


def _check_bridges(
    coords: np.ndarray,
    edges: np.ndarray,
    depth: np.ndarray,
    colour: np.ndarray,
    F: np.ndarray,
    cams: list[str],
    odo: Odometry,
    info: dict[str, Any],
) -> tuple[np.ndarray, np.ndarray]:
    """The parts hanging on one transition re-placed by their views (map_verify.py); the
    edges' consistency flags redone for the new poses."""
    ref = info["view_reference"]
    verifier = BridgeVerifier(
        coords, edges, depth, colour, CameraModel(*info["camera_models"][ref]), F[:, cams.index(ref)], odo
    )
    coords = verifier.run()
    info["bridges"] = {
        "checked": verifier.checked,
        "moved": len(verifier.changed),
        "places_moved": verifier.places_moved,
    }
    ok = _consistent([(int(p), int(a), int(q), 1.0) for p, a, q, _ in edges], coords, np.ones(len(coords), bool), odo)
    edges = edges.copy()
    edges[:, 3] = ok
    return coords, edges


def _idm_labels(
    table: Any,
    walks: Any,
    pairs: list[tuple[int, int]],
    cams: list[str],
    given: np.ndarray,
    cfg: PairLabelConfig | None,
    info: dict[str, Any],
) -> tuple[np.ndarray, np.ndarray]:
    """Label `pairs` with the pixel IDM trained on the walks, refined where `given` agrees."""
    wpairs, wacts = [], []
    for ids in walks.episode_steps().values():
        for a, b in zip(ids, ids[1:]):
            rec = walks.steps[a].action(OWN_SOURCES)
            if (
                rec is not None
                and not rec.blocked
                and rec.action != Action.STAY
                and "robot" in walks.steps[a].rows
                and "robot" in walks.steps[b].rows
            ):
                wpairs.append((a, b))
                wacts.append(int(rec.action))
    if not wpairs:
        raise UsageError("the walks hold no executed move with robot-camera frames before and after it")
    wa, wb = transition_views(walks, wpairs, ["robot"])
    # a commanded move whose view did not change did not happen (a slip): its label would be wrong
    moved = unchanged_views(wa[:, 0], wb[:, 0]) < (cfg or PairLabelConfig()).slip_similarity
    info["idm_walk_slips_dropped"] = int((~moved).sum())
    walk_set = (wa[moved], wb[moved], np.array(wacts)[moved])
    ha, hb = transition_views(table, pairs, cams)
    net = train_pair_net([walk_set], cfg)
    actions, conf = predict_moves(net, ha, hb)
    info["idm_walk_transitions"] = len(wpairs)
    # second round: the human pairs the first is sure of (and, where the logs have labels, agrees with)
    sure = conf >= (cfg or PairLabelConfig()).sure
    if (given >= 0).any():
        info["idm_agrees_with_labels"] = round(float((actions == given)[given >= 0].mean()), 4)
        sure &= (given < 0) | (actions == given)
    info["idm_second_round_pairs"] = int(sure.sum())
    if sure.any():
        net = train_pair_net([walk_set, (ha[sure], hb[sure], actions[sure])], cfg)
        actions, conf = predict_moves(net, ha, hb)
    return actions, conf


def _places(table: Any, cams: list[str]) -> tuple[np.ndarray, list[int]]:
    """Place of every step (-1 without a human view) and each place's first step."""
    key_of: dict[bytes, int] = {}
    place_of = np.full(len(table.steps), -1, dtype=np.int64)
    first_step: list[int] = []
    for sid, s in enumerate(table.steps):
        present = [c for c in cams if c in s.rows]
        if not present:
            continue
        key = b"|".join(c.encode() + table.image(sid, c).tobytes() for c in present)
        p = key_of.setdefault(key, len(key_of))
        if p == len(first_step):
            first_step.append(sid)
        place_of[sid] = p
    return place_of, first_step


def _largest_part(P: int, pq: np.ndarray) -> int:
    """Places in the largest connected part of the transition graph."""
    parent = np.arange(P)

    def root(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = int(parent[x])
        return x

    for a, b in pq.tolist():
        ra, rb = root(a), root(b)
        if ra != rb:
            parent[ra] = rb
    roots = np.array([root(x) for x in range(P)])
    return int(np.bincount(roots).max()) if P else 0


def _place_by_appearance(
    table: Any,
    cams: list[str],
    place_of: np.ndarray,
    first_step: list[int],
    pairs: list[tuple[int, int]],
    actions: np.ndarray,
    conf: np.ndarray,
    odo: Odometry,
    cfg: LinkConfig | None,
    info: dict[str, Any],
) -> tuple[np.ndarray, list[int], np.ndarray, np.ndarray]:
    """Places linked by appearance and aligned by consensus (place_links.py); steps placed at one
    pose merged into one place. Returns (place_of, first_step, coords, placed) of the merged places."""
    cfg = cfg or LinkConfig()
    P = len(first_step)
    shape = table.image(first_step[0], next(c for c in cams if c in table.steps[first_step[0]].rows)).shape
    images = {
        c: np.stack(
            [table.image(sid, c) if c in table.steps[sid].rows else np.zeros(shape, np.uint8) for sid in first_step]
        )
        for c in cams
    }
    feats = link_features(images, cfg.size)
    episode_of = {name: k for k, name in enumerate(table.episode_steps())}
    episode = np.array([episode_of[table.steps[sid].episode] for sid in first_step])
    label = {pair: (int(a), float(p)) for pair, a, p in zip(pairs, actions, conf)}
    chains = []
    for ids in table.episode_steps().values():
        ids = [i for i in ids if place_of[i] >= 0]
        if not ids:
            continue
        acts, ps = zip(*[label.get((x, y), (-1, 0.0)) for x, y in zip(ids, ids[1:])]) if len(ids) > 1 else ((), ())
        chains.append(([int(place_of[i]) for i in ids], list(acts), list(ps)))
    segs = segments(chains, cfg)
    links = appearance_links(feats, episode, cfg)
    best: tuple[float, np.ndarray, np.ndarray] | None = None
    for h0 in range(odo.n_headings):  # odometry depends on the absolute heading: try each root heading
        coords, placed, score = align(P, segs, links, odo, cfg, h0)
        if best is None or score > best[0]:
            best = (score, coords, placed)
    assert best is not None
    _, coords, placed = best
    # one place per pose: the first place placed there stands for the others
    key: dict[tuple[int, int, int], int] = {}
    merged = np.full(P, -1, np.int64)
    rep: list[int] = []
    for q in np.flatnonzero(placed):
        k = (int(coords[q, 0]), int(coords[q, 1]), int(coords[q, 2]))
        if k not in key:
            key[k] = len(rep)
            rep.append(int(q))
        merged[q] = key[k]
    new_place_of = np.where(place_of >= 0, merged[np.maximum(place_of, 0)], -1)
    info.update(
        {
            "places_by": "appearance",
            "links": int(len(links[0])),
            "segments": len(segs),
            "link_agreement": round(float(best[0]), 1),
            "steps_placed": int((new_place_of >= 0).sum()),
        }
    )
    return (new_place_of, [first_step[q] for q in rep], coords[rep], np.ones(len(rep), bool))


def _transitions(
    table: Any, place_of: np.ndarray, labels: Sequence[Source]
) -> tuple[list[tuple[int, int]], np.ndarray, np.ndarray]:
    """Consecutive step pairs of every episode (both with human views, the move not blocked),
    each one's label from `labels` (-1 without one) and its confidence."""
    pairs: list[tuple[int, int]] = []
    acts: list[int] = []
    conf: list[float] = []
    for ids in table.episode_steps().values():
        for a_id, b_id in zip(ids, ids[1:]):
            if place_of[a_id] < 0 or place_of[b_id] < 0:
                continue
            rec = table.steps[a_id].action(labels) if labels else None
            if rec is not None and rec.blocked:
                continue
            pairs.append((a_id, b_id))
            acts.append(int(rec.action) if rec is not None else -1)
            conf.append(float(rec.confidence or 1.0) if rec is not None else 0.0)
    return pairs, np.array(acts, dtype=np.int64), np.array(conf)


def _edges(pq: np.ndarray, actions: np.ndarray, confidence: np.ndarray) -> list[tuple[int, int, int, float]]:
    """Transitions with their votes' weight: the label's odds p / (1 - p), so a sure
    label outweighs any number of doubtful ones and the map grows through sure ones first."""
    p = np.clip(confidence, 1e-6, 1 - 1e-12)
    odds = p / (1 - p)
    return [(int(a_), int(b), int(c), float(w)) for (a_, c), b, w in zip(pq, actions, odds)]


def _place(
    P: int, edges: list[tuple[int, int, int, float]], odo: Odometry
) -> tuple[np.ndarray, np.ndarray, list[bool]]:
    """Coordinates for the largest connected part, trying every root heading."""
    adj: list[list[tuple[int, int, bool, float]]] = [[] for _ in range(P)]
    for p, a, q, w in edges:
        adj[p].append((q, a, True, w))  # forward: q = odo(p, a)
        adj[q].append((p, a, False, w))  # backward: p = odo^-1(q, a)
    degree = np.array([len(n) for n in adj])
    root = int(np.argmax(degree))
    best: tuple[int, np.ndarray, np.ndarray] | None = None
    for h0 in range(odo.n_headings):
        coords, placed = _grow(P, adj, odo, root, h0)
        ok = _consistent(edges, coords, placed, odo)
        score = sum(ok)
        if best is None or score > best[0]:
            best = (score, coords, placed)
    assert best is not None
    _, coords, placed = best
    return coords, placed, _consistent(edges, coords, placed, odo)


def _grow(
    P: int, adj: list[list[tuple[int, int, bool, float]]], odo: Odometry, root: int, h0: int
) -> tuple[np.ndarray, np.ndarray]:
    coords = np.zeros((P, 3), dtype=np.int64)
    placed = np.zeros(P, dtype=bool)
    votes: dict[int, dict[tuple[int, int, int], float]] = defaultdict(lambda: defaultdict(float))
    heap: list[tuple[float, int]] = [(-1.0, root)]
    votes[root][(0, 0, h0)] = 1.0
    while heap:
        _, p = heapq.heappop(heap)
        if placed[p]:
            continue
        c, _w = max(votes[p].items(), key=lambda kv: kv[1])
        coords[p] = c
        placed[p] = True
        here = np.array([c])
        for q, a, fwd, w in adj[p]:
            if placed[q]:
                continue
            t = odo.apply(here, a) if fwd else odo.invert(here, a)
            k = (int(t[0, 0]), int(t[0, 1]), int(t[0, 2]))
            votes[q][k] += w
            heapq.heappush(heap, (-max(votes[q].values()), q))
    return coords, placed


def _consistent(
    edges: list[tuple[int, int, int, float]], coords: np.ndarray, placed: np.ndarray, odo: Odometry
) -> list[bool]:
    if not edges:
        return []
    e = np.array([(p, a, q) for p, a, q, _ in edges], dtype=np.int64)
    ok = placed[e[:, 0]] & placed[e[:, 2]]
    pred = np.empty((len(e), 3), dtype=np.int64)
    for a in Action:
        m = e[:, 1] == int(a)
        if m.any():
            pred[m] = odo.apply(coords[e[m, 0]], a)
    ok &= (pred == coords[e[:, 2]]).all(axis=1)
    return [bool(x) for x in ok]
