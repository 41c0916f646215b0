"""Training-from-logs benchmarks (bench/RESULTS.md, "Training from logs"). Each part prints one JSON line.

(a) throughput: FDN training images/s fed from a log directory (StepTable over
    the memory-mapped frame cache, AlignedPairs batches, the DistributedSampler
    stream) as a ratio to the same model and loop fed tensors already in memory;
    interleaved blocks, best of --repeats. Target >= 0.9.

    python bench/learning.py throughput --logs DIR [--steps 8 --repeats 3]

(b) navworld: the cpu preset within a CPU-time budget per model on NavWorld sim
    logs (500 demos x 20 steps with every camera, 2000 robot random walks; made
    with `legnav sim` if --data is empty): FDN top-1 retrieval among K=50 held-out
    states, robot camera (never trained on) against each human camera, for the
    cycle, triplet and cycle+triplet losses; IDM held-out accuracy; IDM and flow
    labels against the EXPERT actions. Targets: cycle top-1 >= 0.9, IDM >= 0.95,
    IDM labels >= 0.9.

    python bench/learning.py navworld --data /tmp/l1/navworld --work /tmp/l1/bench --budget 30m

Images/s counts the four images of every aligned sample (I_i^p, I_j^q and the
targets I_i^q, I_j^p).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from legnav.learning.data.datasets import AlignedPairs, StepTable, split_episodes
from legnav.learning.models.device import autocast, resolve_precision
from legnav.learning.train.distributed import DistInfo, StepBatches
from legnav.learning.models.fdn import FDN, preset, to_input
from legnav.learning.train.fdn import FDNObjective
from legnav.schemas import Role


def _duration_s(text: str) -> float:
    m = re.fullmatch(r"(\d+(?:\.\d+)?)([smh]?)", text.strip())
    if not m:
        raise SystemExit(f"bad duration {text!r}")
    return float(m.group(1)) * {"": 1, "s": 1, "m": 60, "h": 3600}[m.group(2)]


# -- (a) throughput ------------------------------------------------------------------------


def throughput(args: argparse.Namespace) -> dict[str, Any]:
    torch.set_num_threads(args.threads)
    cfg = preset(args.preset)
    t = time.perf_counter()
    table = StepTable.load(args.logs, size=cfg.image_size, cache_dir=args.cache_dir, progress=False)
    first_load_s = time.perf_counter() - t
    t = time.perf_counter()
    table = StepTable.load(args.logs, size=cfg.image_size, cache_dir=args.cache_dir, progress=False)
    cached_load_s = time.perf_counter() - t
    cams = table.cameras(Role.HUMAN)
    split = split_episodes(table.episodes(), val_fraction=0.1, seed=0)
    pairs = AlignedPairs(table, cameras=cams, episodes=split.train)
    batches = StepBatches(len(pairs), cfg.batch_size, DistInfo(), seed=0)
    device = torch.device("cpu")
    precision = resolve_precision(args.precision, device)
    torch.manual_seed(0)
    objective = FDNObjective(FDN(cfg))
    opt = torch.optim.Adam(objective.parameters(), lr=cfg.lr)
    n_total = args.steps * args.repeats + 1
    # The in-memory side: the very same batches, gathered once into RAM beforehand.
    memory = []
    for s in range(n_total):
        b = pairs.batch(batches.indices(s), batches.rng(s))
        memory.append((torch.from_numpy(b.images.copy()), torch.from_numpy(b.state_ids)))

    def train_step(images: torch.Tensor, ids: torch.Tensor) -> None:
        x = to_input(images, device)
        with autocast(device, precision):
            loss = objective(x, ids)[0]
        opt.zero_grad(set_to_none=True)
        loss.float().backward()
        opt.step()

    train_step(*memory[0])  # warm-up (allocator, kernels)
    rates: dict[str, list[float]] = {"logs": [], "memory": []}
    data_s = 0.0
    step = 1
    for r in range(args.repeats):
        for side in ("logs", "memory") if r % 2 == 0 else ("memory", "logs"):
            t = time.perf_counter()
            for k in range(args.steps):
                s = step + k
                if side == "logs":
                    td = time.perf_counter()
                    b = pairs.batch(batches.indices(s), batches.rng(s))
                    images, ids = torch.from_numpy(b.images), torch.from_numpy(b.state_ids)
                    data_s += time.perf_counter() - td
                else:
                    images, ids = memory[s]
                train_step(images, ids)
            rates[side].append(args.steps * cfg.batch_size * 4 / (time.perf_counter() - t))
        step += args.steps
    logs_rate, mem_rate = max(rates["logs"]), max(rates["memory"])
    return {
        "part": "throughput", "preset": args.preset, "precision": precision, "threads": args.threads,
        "logs": len(table.logs), "aligned_steps": len(pairs),
        "from_logs_img_per_s": round(logs_rate, 2), "in_memory_img_per_s": round(mem_rate, 2),
        "ratio": round(logs_rate / mem_rate, 3),
        "data_time_share": round(data_s / (args.repeats * args.steps * cfg.batch_size * 4 / np.mean(rates["logs"])), 4),
        "first_load_s": round(first_load_s, 2), "cached_load_s": round(cached_load_s, 2),
        "decoded_on_second_load": table.decoded,
        "repeats": args.repeats, "steps_per_block": args.steps, "load_avg_1min": round(os.getloadavg()[0], 1),
    }  # fmt: skip


# -- (b) navworld --------------------------------------------------------------------------


def _ensure_data(data: Path) -> tuple[Path, Path]:
    demos, walks = data / "demos", data / "walks"
    from legnav.sim import make_world
    from legnav.sim.collect import collect_demos, collect_walks

    if not any(demos.glob("*.mcap")) or not any(walks.glob("*.mcap")):
        with make_world("navworld", seed=0, image_size=64) as world:
            if not any(demos.glob("*.mcap")):
                collect_demos(world, demos, n=500, steps=20, seed=0, rig="all", progress=False)
            if not any(walks.glob("*.mcap")):
                collect_walks(world, walks, n=2000, max_steps=30, seed=0, progress=False)
    return demos, walks


def navworld(args: argparse.Namespace) -> dict[str, Any]:
    from legnav.learning.labels.idm_labels import idm_labels
    from legnav.log.labels import write_labels
    from legnav.learning.labels.flow_labels import flow_labels
    from legnav.learning.evaluation.metrics import fdn_reconstruction, fdn_retrieval, idm_accuracy, label_accuracy
    from legnav.learning.models.fdn import load_fdn
    from legnav.learning.train.fdn import TrainFDNOptions, train_fdn
    from legnav.learning.train.idm import TrainIDMOptions, load_idm, train_idm
    from legnav.learning.data.datasets import Split
    from legnav.log import expand_logs
    from legnav.schemas import Source

    torch.set_num_threads(args.threads)
    demos, walks = _ensure_data(Path(args.data))
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    device = torch.device("cpu")
    out: dict[str, Any] = {
        "part": "navworld",
        "budget_cpu_s_per_model": args.budget,
        "threads": args.threads,
        "k": args.k,
    }
    fdns: dict[str, Path] = {}
    demo_table = None
    for loss in args.losses.split(","):
        path = work / f"fdn_{loss.replace('+', '_')}.pt"
        if not (args.reuse and path.exists()):
            train_fdn(TrainFDNOptions(
                logs=[str(demos)], output=path, preset="cpu", loss=loss, steps=1_000_000, cpu_time_limit_s=args.budget,
                threads=args.threads, cache_dir=args.cache_dir, rerun=work / f"fdn_{loss.replace('+', '_')}.rrd",
                checkpoint_every=100, force=True, progress=False,
            ))  # fmt: skip
        fdns[loss] = path
        fdn, payload = load_fdn(path, device)
        if demo_table is None:
            demo_table = StepTable.load([demos], size=fdn.cfg.image_size, cache_dir=args.cache_dir, progress=False)
        held = Split.from_dict(payload["split"]).held_out(demo_table.episodes())
        precision = resolve_precision("auto", device)
        res = {
            g: fdn_retrieval(fdn, demo_table, episodes=held, query_camera="robot", gallery_camera=g, k=args.k,
                             device=device, precision=precision).top1
            for g in ("head", "chest", "waist")
        }  # fmt: skip
        human = {
            f"{a}->{b}": fdn_retrieval(fdn, demo_table, episodes=held, query_camera=a, gallery_camera=b, k=args.k,
                                       device=device, precision=precision).top1
            for a, b in (("head", "waist"), ("waist", "head"), ("chest", "head"))
        }  # fmt: skip
        recon = fdn_reconstruction(
            fdn, demo_table, episodes=held, cameras=["head", "chest", "waist"], device=device, precision=precision
        )
        out[loss] = {
            "steps": payload["step"], "train_cpu_s": round(payload.get("train_cpu_s", 0), 1),
            "train_wall_s": round(payload.get("train_wall_s", 0), 1),
            "robot_to_human_top1": {k: round(v, 3) for k, v in res.items()},
            "robot_to_human_top1_mean": round(float(np.mean(list(res.values()))), 3),
            "human_to_human_top1": {k: round(v, 3) for k, v in human.items()},
            "recon_l1": round(recon["l1"], 4), "copy_state_image_l1": round(recon["copy_state_image_l1"], 4),
            "held_out_episodes": len(held),
        }  # fmt: skip
        print(json.dumps({"progress": loss, **out[loss]}), file=sys.stderr, flush=True)

    # IDM on the cycle FDN, trained on the walks, evaluated on held-out walks.
    fdn_path = fdns.get("cycle") or next(iter(fdns.values()))
    idm_path = work / "idm.pt"
    if not (args.reuse and idm_path.exists()):
        train_idm(TrainIDMOptions(
            logs=[str(walks)], fdn=fdn_path, output=idm_path, steps=args.idm_steps, cpu_time_limit_s=args.budget,
            threads=args.threads, cache_dir=args.cache_dir, force=True, progress=False,
        ))  # fmt: skip
    fdn, _ = load_fdn(fdn_path, device)
    idm, idm_payload = load_idm(idm_path, device)
    walk_table = StepTable.load([walks], size=fdn.cfg.image_size, cache_dir=args.cache_dir, progress=False)
    held = Split.from_dict(idm_payload["split"]).held_out(walk_table.episodes())
    acc = idm_accuracy(fdn, idm, walk_table, episodes=held, cameras=["robot"], device=device)
    out["idm"] = {"fdn": fdn_path.name, "steps": idm_payload["step"], "held_out_accuracy": round(acc.accuracy, 4),
                  "held_out_transitions": acc.n, "confusion": acc.confusion}  # fmt: skip

    # Labels of the demonstrations (human cameras only) against their EXPERT actions.
    t = time.process_time()
    assert demo_table is not None
    labels = idm_labels(demo_table, fdn, idm, cameras=["head", "chest", "waist"], device=device)
    for log_id, path in enumerate(demo_table.logs):
        if labels.get(log_id):
            write_labels(path, labels[log_id], Source.IDM, log_sha256=demo_table.stores[log_id].sha256)
    idm_label_cpu_s = time.process_time() - t
    t = time.process_time()
    for path in expand_logs([demos]):
        labs = flow_labels(path, cameras=["head", "chest", "waist"])
        write_labels(path, labs, Source.FLOW)
    flow_cpu_s = time.process_time() - t
    acc_all = label_accuracy([demos], (Source.IDM, Source.FLOW))
    fdn_split = Split.from_dict(load_fdn(fdn_path, device)[1]["split"])
    held_logs = sorted({demo_table.logs[s.log_id] for s in demo_table.steps if s.episode in set(fdn_split.val)})
    acc_held = label_accuracy(held_logs, (Source.IDM, Source.FLOW))
    out["labels"] = {
        "idm_accuracy": round(acc_all["idm"].accuracy, 4),
        "idm_accuracy_fdn_held_out": round(acc_held["idm"].accuracy, 4),
        "flow_accuracy": round(acc_all["flow"].accuracy, 4),
        "flow_accuracy_fdn_held_out": round(acc_held["flow"].accuracy, 4),
        "steps": acc_all["idm"].n,
        "idm_confusion": acc_all["idm"].confusion,
        "flow_confusion": acc_all["flow"].confusion,
        "idm_label_cpu_s": round(idm_label_cpu_s, 1), "flow_label_cpu_s": round(flow_cpu_s, 1),
    }  # fmt: skip
    out["load_avg_1min"] = round(os.getloadavg()[0], 1)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="part", required=True)
    a = sub.add_parser("throughput")
    a.add_argument("--logs", nargs="+", required=True)
    a.add_argument("--preset", default="cpu")
    a.add_argument("--steps", type=int, default=8, help="steps per timed block")
    a.add_argument("--repeats", type=int, default=3)
    a.add_argument("--threads", type=int, default=1)
    a.add_argument("--precision", default="auto")
    a.add_argument("--cache-dir", type=Path)
    b = sub.add_parser("navworld")
    b.add_argument("--data", default="/tmp/legnav_bench/navworld")
    b.add_argument("--work", default="/tmp/legnav_bench/work")
    b.add_argument("--budget", type=_duration_s, default=1800.0, help="CPU time per model (default 30m)")
    b.add_argument("--losses", default="cycle,triplet,cycle+triplet")
    b.add_argument("--k", type=int, default=50)
    b.add_argument("--idm-steps", type=int, default=6000)
    b.add_argument("--threads", type=int, default=1)
    b.add_argument("--reuse", action="store_true", help="keep checkpoints already in --work")
    b.add_argument("--cache-dir", type=Path)
    args = ap.parse_args()
    result = throughput(args) if args.part == "throughput" else navworld(args)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
