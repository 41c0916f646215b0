"""Where does the imitation chain lose its success? A decomposition for Table I.

    python studies/chain_decomposition.py --fdn demo/models/fdn.pt --upn demo/models/upn.pt --world navworld

Runs the evaluation's tasks (exact optimal distance d, task seed, goal image from a
random human camera, limit ceil(1.5 d), success = the goal state) with one planner,
exhaustive search: every sequence of `--depth` moves is rolled out, scored by the
Huber distance (the UPN's own) between the FDN-feature latent along it and the goal
latent, the sequence that comes closest earliest wins, and its first action is
executed (MPC). Only the ingredients change between rows:

* dynamics `true`: the simulator's next states, each encoded from the camera that
  observes (an oracle model: no learnt part but the FDN's features);
* dynamics `learnt`: the UPN's latent dynamics M(z, a);
* observations and goal from the robot camera or from a human camera.

So `true` with robot observations and a robot-view goal measures what the FDN's
features allow at all; with the human goal (the task) their perspective gap;
`learnt` the UPN's dynamics; `learnt` on human observations the dynamics on the
perspective they were trained on (no transfer). The last row is the UPN's own MPC
policy (gradient planner) on the same tasks. Prints a table and one JSON line.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import time
from typing import Any

import torch
import torch.nn.functional as F

from legnav.learning.evaluation.evaluate import task_rng, wilson_interval
from legnav.learning.models.imitation import N_ACTIONS
from legnav.learning.models.mpc import MPCPolicy
from legnav.learning.policy import load_policy
from legnav.schemas import Action
from legnav.sim import make_world
from legnav.sim.rig import ROBOT_CAMERA

MOVES = (Action.FORWARD, Action.BACKWARD, Action.LEFT, Action.RIGHT)


class SearchPlanner:
    """Exhaustive search over `depth` moves in the UPN's latent space."""

    def __init__(self, policy: MPCPolicy, world: Any, depth: int) -> None:
        self.policy, self.world, self.upn = policy, world, policy.upn
        self.seqs = list(itertools.product(MOVES, repeat=depth))
        self.onehot = F.one_hot(torch.tensor([[int(a) for a in q] for q in self.seqs]), N_ACTIONS).float()
        self._z: dict[tuple[Any, str], torch.Tensor] = {}

    def z(self, state: Any, camera: str) -> torch.Tensor:
        key = (state, camera)
        if key not in self._z:
            self._z[key] = self.policy._encode(self.world.render(state, camera))
        return self._z[key]

    def _dist(self, z: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return F.huber_loss(z, goal.expand_as(z), reduction="none", delta=self.upn.config.huber_delta).sum(-1)

    @torch.no_grad()
    def act(self, state: Any, camera: str, goal: torch.Tensor, dynamics: str) -> Action:
        z0 = self.z(state, camera)
        if dynamics == "learnt":
            along = self._dist(self.upn.rollout(z0.expand(len(self.seqs), -1), self.onehot)[:, 1:], goal)  # (N, depth)
        else:
            paths = []
            for seq in self.seqs:
                s, path = state, []
                for a in seq:
                    s = self.world.move(s, a)[0]
                    path.append(s)
                paths.append(path)
            states = list(dict.fromkeys(s for p in paths for s in p))
            d = self._dist(torch.cat([self.z(s, camera) for s in states]), goal)
            at = {s: i for i, s in enumerate(states)}
            along = torch.stack([d[[at[s] for s in p]] for p in paths])
        best = along.min(-1)
        score = best.values + 1e-3 * best.indices  # the closest, and of those the earliest
        if float(self._dist(z0, goal)) <= float(score.min()):
            return Action.STAY
        return self.seqs[int(score.argmin())][0]


def run(
    world: Any,
    planner: SearchPlanner,
    tasks: list[tuple[Any, Any, str]],
    distance: int,
    *,
    dynamics: str,
    obs: str,
    goal_view: str,
) -> int:
    wins = 0
    for start, goal, human in tasks:
        cam_obs = human if obs == "human" else ROBOT_CAMERA
        z_goal = planner.z(goal, human if goal_view == "human" else ROBOT_CAMERA)
        s = start
        for _ in range(math.ceil(1.5 * distance)):
            if s == goal:
                break
            if dynamics == "upn-mpc":
                planner.policy._z_goal = z_goal
                a = planner.policy.act(world.render(s, ROBOT_CAMERA)).action
            else:
                a = planner.act(s, cam_obs, z_goal, dynamics)
            s = world.move(s, a)[0]
        wins += s == goal
    return wins


ROWS = (
    ("true", "robot", "robot", "true dynamics, robot view, robot-view goal (what the features allow)"),
    ("true", "robot", "human", "true dynamics, robot view, human goal (the features' perspective gap)"),
    ("learnt", "human", "human", "learnt dynamics, human view, human goal (no transfer)"),
    ("learnt", "robot", "human", "learnt dynamics, robot view, human goal (the chain, search planner)"),
    ("upn-mpc", "robot", "human", "the UPN's own MPC policy (gradient planner), as `legnav eval`"),
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fdn", required=True)
    ap.add_argument("--upn", required=True)
    ap.add_argument("--world", default="navworld")
    ap.add_argument("--distances", default="2,5")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--depth", type=int, default=4, help="moves searched per replan (4: 256 sequences)")
    ap.add_argument("--seed", type=int, default=1000, help="task seed (legnav eval's default)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    world = make_world(args.world)
    policy = load_policy(args.upn, fdn=args.fdn, threads=1)
    planner = SearchPlanner(policy, world, args.depth)
    out: dict[str, Any] = {
        "world": args.world,
        "episodes": args.episodes,
        "depth": args.depth,
        "fdn": args.fdn,
        "upn": args.upn,
    }
    distances = [int(d) for d in args.distances.split(",")]
    print(
        f"| {args.world}, {args.episodes} episodes per distance | "
        + " | ".join(f"d = {d}" for d in distances)
        + " | CPU s |"
    )
    print("|---|" + "---|" * (len(distances) + 1))
    tasks_by_d = {}
    for d in distances:
        rng = task_rng(args.seed, d)
        tasks = []
        for _ in range(args.episodes):
            start, goal = world.sample_task(rng, d)
            tasks.append((start, goal, world.human_cameras[int(rng.integers(len(world.human_cameras)))]))
        tasks_by_d[d] = tasks
    for dynamics, obs, goal_view, label in ROWS:
        t0 = time.process_time()
        cells = []
        for d in distances:
            wins = run(world, planner, tasks_by_d[d], d, dynamics=dynamics, obs=obs, goal_view=goal_view)
            lo, hi = wilson_interval(wins, args.episodes)
            out[f"{dynamics}/{obs}/{goal_view}/d{d}"] = round(100 * wins / args.episodes, 1)
            cells.append(f"{100 * wins / args.episodes:.0f} % [{100 * lo:.0f}-{100 * hi:.0f}]")
        print(f"| {label} | " + " | ".join(cells) + f" | {time.process_time() - t0:.0f} |", flush=True)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
