"""How far can imitation of these demonstrations reach at all? An upper-bound check
for Table I: behaviour cloning on *perfect* state features.

    python studies/imitation_bound.py --world navworld --demos 500,2000 --episodes 50

Builds the same demonstrations the paper's chain trains on (expert shortest paths
between random states, `--steps` long, time-reversed and stay-in-place windows of
1..H steps), but replaces the FDN by a perfect state encoding (the lattice pose,
standardised), and trains the strongest easy imitation learner on it: a
goal-conditioned MLP policy (first action of each window, cross-entropy). Then the
same evaluation as `legnav eval` (exact optimal distance d, limit ceil(1.5 d),
success = the goal state, heading included). A learner that plans on FDN features
of human views and acts on robot views starts from worse features than these, so
these success rates bound what the chain can show on this world and data size.
With `--upn-steps N` the repo's UPN (inner gradient-descent planner) trains on the
same perfect features in the same run, for comparison (`--learn-latent`: in a
learnt latent on top of them). Prints one JSON line.

The BC learner's size and training are flags (`--bc-steps`, `--bc-width`,
`--bc-depth`, `--bc-lr`, `--bc-cosine`) so the bound can be checked for
under-training; the defaults are the original 4 000-step, 2x256 setting.
`--bc-features rel` or `pose+rel` adds a better *encoding* of the same perfect
pose: the goal relative to the start (dx, dy rotated into the start's frame,
cos and sin of the heading difference) -- still perfect state information,
only easier for an MLP to use. Every run also reports the training-set fit
(on all of its own windows: the demonstrated first action, and whether the
chosen action is *an* optimal one) and the same optimal-action rate along the
evaluation tasks' expert paths. `--lookup` adds a non-parametric check: how
many evaluation tasks are demonstrated windows at all, and a lookup policy
(the demonstrated action where (state, goal) is a window, else that of the
nearest window in `pose` feature space).
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from legnav.learning.models.imitation import UPN, UPNConfig
from legnav.schemas import REVERSE_ACTION, Action
from legnav.sim import NavEnv, make_world


def perfect_features(world) -> tuple[torch.Tensor, dict]:
    """Standardised (x, y, cos, sin of the heading) of every lattice state."""
    states = world.states()
    raw = torch.tensor([[x, y, math.cos(t), math.sin(t)] for x, y, t in map(world.pose, states)], dtype=torch.float32)
    return (raw - raw.mean(0)) / raw.std(0), {s: i for i, s in enumerate(states)}


def windows(world, index: dict, n: int, steps: int, H: int, seed: int) -> tuple[torch.Tensor, ...]:
    """(start, goal, actions (H), horizon) ids of every window of `n` expert demos + augmentations."""
    rng = np.random.default_rng(seed)
    S, G, A, K = [], [], [], []

    def add(states: list, acts: list) -> None:
        S.append(index[states[0]])
        G.append(index[states[-1]])
        K.append(len(acts))
        A.append([int(a) for a in acts] + [int(Action.STAY)] * (H - len(acts)))

    for _ in range(n):
        s, g = world.sample_task(rng, steps)
        path = world.shortest_path(s, g)
        states = [s]
        for a in path:
            states.append(world.move(states[-1], a)[0])
        for i in range(len(path)):
            for h in range(1, min(H, len(path) - i) + 1):
                add(states[i : i + h + 1], path[i : i + h])
                add(states[i : i + h + 1][::-1], [REVERSE_ACTION[a] for a in reversed(path[i : i + h])])
        for i in range(0, len(states), 5):
            k = int(rng.integers(1, H + 1))
            add([states[i]] * (k + 1), [Action.STAY] * k)
    return torch.tensor(S), torch.tensor(G), torch.tensor(A), torch.tensor(K)


def pair_features(world, kind: str) -> callable:
    """(start ids, goal ids) -> the BC policy's input rows, for feature set `kind`."""
    feats, _ = perfect_features(world)
    poses = torch.tensor([world.pose(s) for s in world.states()], dtype=torch.float64)
    scale = float(poses[:, :2].std(0).mean())

    def rel(si: torch.Tensor, gi: torch.Tensor) -> torch.Tensor:
        (xs, ys, ts), (xg, yg, tg) = poses[si].unbind(-1), poses[gi].unbind(-1)
        dx, dy, c, s = (xg - xs) / scale, (yg - ys) / scale, torch.cos(ts), torch.sin(ts)
        return torch.stack([c * dx + s * dy, -s * dx + c * dy, torch.cos(tg - ts), torch.sin(tg - ts)], -1).float()

    if kind == "pose":
        return lambda si, gi: torch.cat([feats[si], feats[gi]], -1)
    if kind == "rel":
        return rel
    return lambda si, gi: torch.cat([feats[si], feats[gi], rel(si, gi)], -1)


def wilson(k: int, n: int, z: float = 1.96) -> list[float]:
    p, d = k / n, 1 + z * z / n
    c, h = (p + z * z / (2 * n)) / d, z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return [round(max(c - h, 0.0), 3), round(min(c + h, 1.0), 3)]


def evaluate(
    world, act, feats: torch.Tensor, index: dict, distances: list[int], episodes: int, seed: int, *, ids: bool = False
) -> dict:
    """Success rate per distance; `act(start, goal)` gets feature rows (or state ids with `ids`)."""
    env = NavEnv(world)
    out = {}
    for d in distances:
        rng = np.random.default_rng([seed, d])
        ok = 0
        for _ in range(episodes):
            s, g = world.sample_task(rng, d)
            env.reset(s, g, step_limit=math.ceil(1.5 * d))
            while not env.done:
                if ids:
                    env.act(act(index[env.state], index[g]))
                else:
                    env.act(act(feats[index[env.state]][None], feats[index[g]][None]))
            ok += int(env.success)
        out[str(d)] = round(ok / episodes, 3)
        out[f"{d}_ci"] = wilson(ok, episodes)
    return out


class Optimality:
    """Is action a optimal from state s to goal g (lowers the distance, or STAY at the goal)?"""

    def __init__(self, world) -> None:
        self.planner, self.lattice, self._to = world.planner, world.lattice, {}
        self.next = torch.from_numpy(np.asarray(world.lattice.next)).long()  # (n, 5) next state per ACTIONS

    def to(self, g: int) -> torch.Tensor:
        if g not in self._to:
            self._to[g] = torch.from_numpy(self.planner.distances_to(g))
        return self._to[g]

    def __call__(self, si: torch.Tensor, gi: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        ok = torch.zeros(len(si), dtype=torch.bool)
        nxt = self.next[si, act]
        for g in torch.unique(gi).tolist():
            m = gi == g
            dist = self.to(g)
            here, there = dist[si[m]], dist[nxt[m]]
            ok[m] = torch.where(here == 0, act[m] == int(Action.STAY), there == here - 1)
        return ok


def path_windows(world, index: dict, distances: list[int], episodes: int, seed: int) -> tuple[torch.Tensor, ...]:
    """(state, goal) ids along the expert paths of the evaluation tasks (same seed and tasks as `evaluate`)."""
    S, G = [], []
    for d in distances:
        rng = np.random.default_rng([seed, d])
        for _ in range(episodes):
            s, g = world.sample_task(rng, d)
            for a in world.shortest_path(s, g):
                S.append(index[s])
                G.append(index[g])
                s = world.move(s, a)[0]
    return torch.tensor(S), torch.tensor(G)


def fit_report(policy_actions, opt: Optimality, S, G, A, ES, EG) -> dict:
    """Training-set fit (label accuracy, optimal-action rate) and optimal-action rate on eval-task paths."""
    pred = policy_actions(S, G)
    pe = policy_actions(ES, EG)
    return {
        "train_label_acc": round(float((pred == A[:, 0]).float().mean()), 4),
        "train_label_optimal": round(float(opt(S, G, A[:, 0]).float().mean()), 4),
        "train_opt_act": round(float(opt(S, G, pred).float().mean()), 4),
        "evalpath_opt_act": round(float(opt(ES, EG, pe).float().mean()), 4),
    }


def lookup_check(world, feats, index, S, G, A, distances, episodes, ES, EG) -> dict:
    """How much of the evaluation the demonstrations cover, and a lookup policy over the windows."""
    n = len(index)
    key = S.long() * n + G.long()
    table: dict[int, int] = {}
    votes: dict[int, list[int]] = {}
    for k, a in zip(key.tolist(), A[:, 0].tolist()):
        votes.setdefault(k, [0] * len(Action))[a] += 1
    for k, v in votes.items():
        table[k] = int(np.argmax(v))
    X = torch.cat([feats[S], feats[G]], -1)
    goals_seen = set(G.tolist()) | set(S.tolist())

    def act(si: int, gi: int) -> Action:
        a = table.get(si * n + gi)
        if a is None:
            q = torch.cat([feats[si], feats[gi]])[None]
            a = int(A[int(torch.cdist(q, X).argmin()), 0])
        return Action(a)

    out: dict = {"distinct_pairs": len(table)}
    for d in distances:
        rng = np.random.default_rng([1000, d])
        tasks = [world.sample_task(rng, d) for _ in range(episodes)]
        out[f"{d}_task_is_window"] = round(sum(index[s] * n + index[g] in table for s, g in tasks) / episodes, 3)
        out[f"{d}_goal_in_demos"] = round(sum(index[g] in goals_seen for _, g in tasks) / episodes, 3)
    ek = (ES.long() * n + EG.long()).tolist()
    out["evalpath_pairs_in_windows"] = round(sum(k in table for k in ek) / len(ek), 4)
    out["success"] = evaluate(world, act, feats, index, distances, episodes, 1000, ids=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--world", default="navworld")
    ap.add_argument("--demos", default="500", help="comma-separated demonstration counts (default 500)")
    ap.add_argument("--steps", type=int, default=20, help="demonstration length (default 20, as the experiment)")
    ap.add_argument("--horizon", type=int, default=10)
    ap.add_argument("--distances", default="2,5,10")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--bc-steps", type=int, default=4000, help="BC training steps (default 4000)")
    ap.add_argument("--bc-width", type=int, default=256, help="BC hidden width (default 256)")
    ap.add_argument("--bc-depth", type=int, default=2, help="BC hidden layers (default 2)")
    ap.add_argument("--bc-batch", type=int, default=256)
    ap.add_argument("--bc-lr", type=float, default=1e-3)
    ap.add_argument("--bc-cosine", action="store_true", help="cosine-decay the BC learning rate to 0")
    ap.add_argument(
        "--bc-features",
        choices=("pose", "rel", "pose+rel"),
        default="pose",
        help="BC input: start and goal pose (default); rel: goal relative to start "
        "(dx, dy in the start frame, cos/sin of the heading difference); pose+rel: both",
    )
    ap.add_argument("--lookup", action="store_true", help="also the window-coverage / lookup-policy check")
    ap.add_argument("--upn-steps", type=int, default=0, help="also train the repo's UPN this many steps (0: skip)")
    ap.add_argument("--plan-prior", action="store_true", help="the UPN starts its planner from a learnt plan prior")
    ap.add_argument(
        "--learn-latent", action="store_true", help="the UPN plans in a learnt 64-d latent (UPNConfig.learn_latent)"
    )
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    world = make_world(args.world, seed=0, image_size=64)
    feats, index = perfect_features(world)
    D, H = feats.shape[1], args.horizon
    distances = [int(x) for x in args.distances.split(",")]
    result: dict = {"world": args.world, "states": len(index), "episodes": args.episodes, "horizon": H}
    for n in (int(x) for x in args.demos.split(",")):
        S, G, A, K = windows(world, index, n, args.steps, H, args.seed)
        rng = np.random.default_rng(args.seed)
        t0 = time.process_time()
        inp = pair_features(world, args.bc_features)
        layers, w = [], inp(S[:1], G[:1]).shape[1]
        for _ in range(args.bc_depth):
            layers += [nn.Linear(w, args.bc_width), nn.SiLU()]
            w = args.bc_width
        bc = nn.Sequential(*layers, nn.Linear(w, len(Action)))
        opt = torch.optim.Adam(bc.parameters(), args.bc_lr)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(args.bc_steps, 1)) if args.bc_cosine else None
        X = inp(S, G)  # every window's input row, computed once
        for _ in range(args.bc_steps):
            i = torch.from_numpy(rng.integers(len(K), size=args.bc_batch))
            loss = F.cross_entropy(bc(X[i]), A[i, 0])
            opt.zero_grad()
            loss.backward()
            opt.step()
            if sched is not None:
                sched.step()
        train_s = time.process_time() - t0

        def bc_actions(si: torch.Tensor, gi: torch.Tensor) -> torch.Tensor:
            with torch.no_grad():
                return torch.cat(
                    [bc(inp(si[j : j + 65536], gi[j : j + 65536])).argmax(-1) for j in range(0, len(si), 65536)]
                )

        with torch.no_grad():
            bc_rates = evaluate(
                world,
                lambda si, gi: Action(int(bc(inp(torch.tensor([si]), torch.tensor([gi]))).argmax())),
                feats,
                index,
                distances,
                args.episodes,
                1000,
                ids=True,
            )
        row = {
            "windows": len(K),
            "bc": {
                "features": args.bc_features,
                "steps": args.bc_steps,
                "width": args.bc_width,
                "depth": args.bc_depth,
                "lr": args.bc_lr,
                "cosine": args.bc_cosine,
            },
            "bc_success": bc_rates,
            "bc_train_cpu_s": round(train_s, 1),
            "bc_cpu_s": round(time.process_time() - t0, 1),
        }
        optimal = Optimality(world)
        ES, EG = path_windows(world, index, distances, args.episodes, 1000)
        row["bc_fit"] = fit_report(bc_actions, optimal, S, G, A, ES, EG)
        if args.lookup:
            row["lookup"] = lookup_check(world, feats, index, S, G, A, distances, args.episodes, ES, EG)
        if args.upn_steps:
            t0 = time.process_time()
            upn = UPN(
                UPNConfig(
                    feature_dim=D, horizon=H, learn_latent=args.learn_latent, latent_dim=64, plan_prior=args.plan_prior
                )
            )
            upn.set_feature_stats(feats[S])
            opt = torch.optim.Adam(upn.parameters(), 1e-3)
            for _ in range(args.upn_steps):
                i = torch.from_numpy(rng.integers(len(K), size=32))
                loss, _ = upn.imitation_loss(feats[S[i]], feats[G[i]], A[i], K[i])
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(upn.parameters(), 10.0)
                opt.step()
            upn.eval()
            row["upn_success"] = evaluate(
                world,
                lambda z, g: upn.replan(upn.encode(z), upn.encode(g))[0][0],
                feats,
                index,
                distances,
                args.episodes,
                1000,
            )
            row["upn_cpu_s"] = round(time.process_time() - t0, 1)
        result[f"demos_{n}"] = row
        print(json.dumps({"demos": n, **row}), flush=True)
    world.close()
    print(json.dumps(result))


if __name__ == "__main__":
    main()
