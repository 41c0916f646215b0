"""How far can imitation of these demonstrations reach at all? An upper-bound check
for Table I: behaviour cloning on *perfect* state features.

    python bench/imitation_bound.py --world navworld --demos 500,2000 --episodes 50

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

from legnav.learning.imitation import UPN, UPNConfig
from legnav.learning.train_imitation import REVERSE_ACTION
from legnav.schemas import Action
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
        S.append(index[states[0]]); G.append(index[states[-1]]); K.append(len(acts))
        A.append([int(a) for a in acts] + [int(Action.STAY)] * (H - len(acts)))

    for _ in range(n):
        s, g = world.sample_task(rng, steps)
        path = world.shortest_path(s, g)
        states = [s]
        for a in path:
            states.append(world.move(states[-1], a)[0])
        for i in range(len(path)):
            for h in range(1, min(H, len(path) - i) + 1):
                add(states[i:i + h + 1], path[i:i + h])
                add(states[i:i + h + 1][::-1], [REVERSE_ACTION[a] for a in reversed(path[i:i + h])])
        for i in range(0, len(states), 5):
            k = int(rng.integers(1, H + 1))
            add([states[i]] * (k + 1), [Action.STAY] * k)
    return torch.tensor(S), torch.tensor(G), torch.tensor(A), torch.tensor(K)


def evaluate(world, act, feats: torch.Tensor, index: dict, distances: list[int], episodes: int, seed: int) -> dict:
    env = NavEnv(world)
    out = {}
    for d in distances:
        rng = np.random.default_rng([seed, d])
        ok = 0
        for _ in range(episodes):
            s, g = world.sample_task(rng, d)
            env.reset(s, g, step_limit=math.ceil(1.5 * d))
            while not env.done:
                env.act(act(feats[index[env.state]][None], feats[index[g]][None]))
            ok += int(env.success)
        out[str(d)] = round(ok / episodes, 3)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--world", default="navworld")
    ap.add_argument("--demos", default="500", help="comma-separated demonstration counts (default 500)")
    ap.add_argument("--steps", type=int, default=20, help="demonstration length (default 20, as the experiment)")
    ap.add_argument("--horizon", type=int, default=10)
    ap.add_argument("--distances", default="2,5,10")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--bc-steps", type=int, default=4000)
    ap.add_argument("--upn-steps", type=int, default=0, help="also train the repo's UPN this many steps (0: skip)")
    ap.add_argument("--learn-latent", action="store_true", help="the UPN plans in a learnt 64-d latent (UPNConfig.learn_latent)")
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
        bc = nn.Sequential(nn.Linear(2 * D, 256), nn.SiLU(), nn.Linear(256, 256), nn.SiLU(), nn.Linear(256, len(Action)))
        opt = torch.optim.Adam(bc.parameters(), 1e-3)
        for _ in range(args.bc_steps):
            i = torch.from_numpy(rng.integers(len(K), size=256))
            loss = F.cross_entropy(bc(torch.cat([feats[S[i]], feats[G[i]]], -1)), A[i, 0])
            opt.zero_grad(); loss.backward(); opt.step()
        with torch.no_grad():
            bc_rates = evaluate(world, lambda z, g: Action(int(bc(torch.cat([z, g], -1)).argmax())), feats, index,
                                distances, args.episodes, 1000)
        row = {"windows": len(K), "bc_success": bc_rates, "bc_cpu_s": round(time.process_time() - t0, 1)}
        if args.upn_steps:
            t0 = time.process_time()
            upn = UPN(UPNConfig(feature_dim=D, horizon=H, learn_latent=args.learn_latent, latent_dim=64))
            upn.set_feature_stats(feats[S])
            opt = torch.optim.Adam(upn.parameters(), 1e-3)
            for _ in range(args.upn_steps):
                i = torch.from_numpy(rng.integers(len(K), size=32))
                loss, _ = upn.imitation_loss(feats[S[i]], feats[G[i]], A[i], K[i])
                opt.zero_grad(); loss.backward(); nn.utils.clip_grad_norm_(upn.parameters(), 10.0); opt.step()
            upn.eval()
            row["upn_success"] = evaluate(world, lambda z, g: upn.replan(upn.encode(z), upn.encode(g))[0][0], feats,
                                          index, distances, args.episodes, 1000)
            row["upn_cpu_s"] = round(time.process_time() - t0, 1)
        result[f"demos_{n}"] = row
        print(json.dumps({"demos": n, **row}), flush=True)
    world.close()
    print(json.dumps(result))


if __name__ == "__main__":
    main()
