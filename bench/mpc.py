"""MPC replanning latency: `policy.act` (FDN encode + UPN replan) on this CPU.

    python bench/mpc.py --replans 200

Measures, side by side in one run, for 1 and 2 torch threads, with the cpu-preset FDN (64x64, ngf 32, 3 blocks,
d=256) and the default UPN (H=10, 8 inner plan updates as in training, or --inner-steps): the full `act` latency
(p50/p99), the replan alone, and the FDN encode alone; prints one JSON line with
the ratios. Weights are random: latency depends on the architecture, not the values.
Target: p99 <= 50 ms.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from legnav.learning.models.fdn import FDN, preset, to_input
from legnav.learning.models.imitation import UPN, UPNConfig
from legnav.learning.models.mpc import MPCPolicy


def _pct(xs: list[float]) -> dict[str, float]:
    a = np.array(xs) * 1e3
    return {
        "p50_ms": round(float(np.percentile(a, 50)), 2),
        "p99_ms": round(float(np.percentile(a, 99)), 2),
        "mean_ms": round(float(a.mean()), 2),
    }


def measure(threads: int, replans: int, preset_name: str, inner_steps: int) -> dict:
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    fdn = FDN(preset(preset_name)).eval()
    upn = UPN(
        UPNConfig(feature_dim=fdn.cfg.feature_dim, image_size=fdn.cfg.image_size, mpc_inner_steps=inner_steps)
    ).eval()
    policy = MPCPolicy(upn, fdn, device="cpu")
    rng = np.random.default_rng(0)
    size = fdn.cfg.image_size
    imgs = [rng.integers(0, 256, (size, size, 3), dtype=np.uint8) for _ in range(8)]
    policy.set_goal(imgs[0])
    for i in range(5):  # warm-up
        policy.act(imgs[i % 8])
    act, replan, encode = [], [], []
    for i in range(replans):
        act.append(policy.act(imgs[i % 8]).latency_s)
        with torch.no_grad():
            t0 = time.perf_counter()
            f = fdn.state(to_input(torch.from_numpy(imgs[i % 8])[None], "cpu"))
            encode.append(time.perf_counter() - t0)
            z = upn.encode(f)
            t0 = time.perf_counter()
            upn.replan(z, policy._z_goal)
            replan.append(time.perf_counter() - t0)
    return {"act": _pct(act), "replan": _pct(replan), "encode": _pct(encode)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--replans", type=int, default=200)
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--inner-steps", type=int, default=UPNConfig().mpc_inner_steps)
    ap.add_argument("--threads", default="1,2", help="thread counts to compare (default 1,2)")
    args = ap.parse_args()
    counts = [int(t) for t in args.threads.split(",")]
    res = {t: measure(t, args.replans, args.preset, args.inner_steps) for t in counts}
    out = {
        "bench": "mpc",
        "preset": args.preset,
        "horizon": UPNConfig().horizon,
        "inner_steps": args.inner_steps,
        "replans": args.replans,
        **{f"threads_{t}": r for t, r in res.items()},
        "replan_share_of_act_p50": {t: round(r["replan"]["p50_ms"] / r["act"]["p50_ms"], 3) for t, r in res.items()},
        "best_act_p99_over_target_50ms": round(min(r["act"]["p99_ms"] for r in res.values()) / 50.0, 3),
    }
    if 1 in res and 2 in res:
        out["act_p50_ratio_2_over_1_threads"] = round(res[2]["act"]["p50_ms"] / res[1]["act"]["p50_ms"], 3)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
