"""Where training runs: CUDA when present (one GPU per rank), else the CPU; and
at what precision: bf16 autocast where the hardware does bf16 matrix maths
(CUDA, or a CPU with AMX / AVX512-BF16, about 3x faster here), else fp32."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch

from ...errors import UsageError

PRECISIONS = ("auto", "bf16", "fp32")


def pick_device(local_rank: int = 0, *, prefer: str = "auto") -> torch.device:
    """`prefer`: auto (CUDA when present), cpu or cuda."""
    if prefer not in ("auto", "cpu", "cuda"):
        raise UsageError(f"--device must be auto, cpu or cuda; got {prefer!r}")
    if prefer == "cpu":
        return torch.device("cpu")
    if torch.cuda.is_available():
        return torch.device("cuda", local_rank % torch.cuda.device_count())
    if prefer == "cuda":
        raise UsageError("--device cuda: no CUDA device is available")
    return torch.device("cpu")


def _cpu_has_bf16() -> bool:
    for probe in ("_is_amx_tile_supported", "_is_avx512_bf16_supported"):
        fn = getattr(torch.cpu, probe, None)
        if fn is not None and fn():
            return True
    return False


def resolve_precision(precision: str, device: torch.device) -> str:
    if precision not in PRECISIONS:
        raise UsageError(f"--precision must be one of {', '.join(PRECISIONS)}; got {precision!r}")
    if precision != "auto":
        return precision
    if device.type == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "fp32"
    return "bf16" if _cpu_has_bf16() else "fp32"


@contextlib.contextmanager
def autocast(device: torch.device, precision: str) -> Iterator[None]:
    """Mixed precision for the forward pass; weights and optimiser stay fp32."""
    with torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision == "bf16"):
        yield


def set_threads(threads: int | None) -> None:
    """torch's CPU threads (None leaves torch's default, one per core)."""
    if threads is None:
        return
    if threads < 1:
        raise UsageError(f"--threads must be at least 1, got {threads}")
    torch.set_num_threads(threads)
