"""What each learning command takes (`legnav train fdn|idm`, `label idm|flow`, `eval fdn|idm|labels`).

Every flag is declared once, here, as a field of the command's options dataclass
(`flags.flag`); `learning/commands.py` derives its parser from these classes and
builds them from the parsed flags, and a caller in Python (the experiment, the
benchmarks, the tests) fills the same class. This module imports nothing heavy, so
`legnav --help` does not load torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..flags import (
    COUNT,
    FRACTION,
    LEARNING_RATE,
    LOGS_HELP,
    SEED,
    THREADS,
    Duration,
    Float,
    Int,
    flag,
    name_list,
    output_file,
)

if TYPE_CHECKING:
    import torch


def _cameras(help: str) -> Any:
    return flag(default=None, type=name_list, help=help)


def _quiet() -> Any:
    return flag("--quiet", default=True, help="no progress bars")


def _json() -> Any:
    return flag(default=False, help="one JSON object")


@dataclass(kw_only=True)
class LogInputs:
    """The log files or folders every learning command reads."""

    logs: list[str] = flag(positional=True, nargs="+", metavar="LOG_OR_DIR", help=LOGS_HELP)


@dataclass(kw_only=True)
class DataOptions(LogInputs):
    """What every command that runs a model over log frames shares: which frames, where
    they are cached, and where the model runs."""

    cameras: list[str] | None = _cameras("comma-separated cameras")
    """Each command redeclares it with its own default in the help."""
    cache_dir: Path | None = flag(
        default=None,
        type=Path,
        metavar="DIR",
        help=("decoded-frame cache (default $LEGNAV_CACHE_DIR/frames or ~/.cache/legnav/frames)"),
    )
    device: str = flag(default="auto", help="auto (CUDA when present, default), cpu or cuda")
    precision: str = flag(
        default="auto", help=("auto (bf16 autocast where the CPU/GPU has bf16 matrix units, else fp32), bf16 or fp32")
    )
    threads: int | None = flag(
        default=None,
        type=THREADS,
        metavar="N",
        help=("CPU threads for torch (default: one per core; 1 is faster on a busy machine)"),
    )
    progress: bool = _quiet()

    def torch_device(self) -> tuple[torch.device, str]:
        """(device, precision), the thread count set first, as every evaluation starts."""
        from .models.device import pick_device, resolve_precision, set_threads

        set_threads(self.threads)
        device = pick_device(prefer=self.device)
        return device, resolve_precision(self.precision, device)


@dataclass(kw_only=True)
class TrainOptions(DataOptions):
    """What `train fdn` and `train idm` share: the checkpoint, the loop's length and
    budget, the split, the optimiser."""

    output: Path = flag("-o", "--output", type=output_file, metavar="MODEL.pt", help="checkpoint to write")
    steps: int = flag(
        type=COUNT, help="total optimisation steps (default %(default)s); with --resume, train until this many"
    )
    """With `resume`, training continues up to this step."""
    resume: bool = flag(default=False, help="continue the checkpoint at -o from its saved step")
    force: bool = flag(default=False, help="overwrite -o and start again")
    val_fraction: float = flag(
        default=0.1,
        type=FRACTION,
        help=("episodes held out (default %(default)s), by a hash of the episode, saved in the checkpoint"),
    )
    seed: int = flag(default=0, type=SEED)
    batch_size: int | None = flag(
        default=None, type=Int(1, 65536), help=("global batch (default 32, split over torchrun ranks)")
    )
    lr: float | None = flag(default=None, type=LEARNING_RATE, help="Adam learning rate (default 0.0035, the paper's)")
    rerun: Path | None = flag(
        default=None, type=output_file, metavar="OUT.rrd", help=("save loss curves (and FDN Figure 6 grids) to OUT.rrd")
    )
    time_limit_s: float | None = flag(
        "--time-limit",
        default=None,
        type=Duration(),
        metavar="T",
        help=("stop and save after this much training time (1800, 30m, 1.5h)"),
    )
    """Stop early (and save) once training has run this long (wall clock)."""
    cpu_time_limit_s: float | None = flag(
        "--cpu-time-limit",
        default=None,
        type=Duration(),
        metavar="T",
        help=("stop and save once training has used this much CPU time (all threads)"),
    )
    """A budget that means the same on a busy machine; for fixed-budget benchmarks."""
    checkpoint_every: int = flag(type=COUNT, metavar="N", help="save every N steps (default %(default)s)")
    log_every: int
    """History rows (and the progress line) every this many steps."""


@dataclass(kw_only=True)
class TrainFDNOptions(TrainOptions):
    """Everything `legnav train fdn` takes."""

    cameras: list[str] | None = _cameras(
        "comma-separated training cameras (default: the rigs' human cameras; the robot camera stays unseen, zero-shot)"
    )
    steps: int = 1000
    checkpoint_every: int = 200
    log_every: int = 10
    preset: str | None = flag(default=None, help="cpu (default) or paper; tiny is for tests")
    """With `resume`, the checkpoint's."""
    loss: str | None = flag(default=None, help="cycle (default), triplet or cycle+triplet")
    """With `resume`, the checkpoint's."""
    figure_every: int = flag(
        default=100, type=COUNT, metavar="N", help="Figure 6 grid every N steps (default %(default)s)"
    )


@dataclass(kw_only=True)
class TrainIDMOptions(TrainOptions):
    """Everything `legnav train idm` takes."""

    fdn: Path = flag(type=Path, metavar="FDN.pt", help="the trained FDN (frozen)", first=True)
    cameras: list[str] | None = _cameras("comma-separated cameras (default: the rigs' robot cameras)")
    steps: int = 3000
    checkpoint_every: int = 1000
    log_every: int = 50
    hidden: int = flag(default=256, type=Int(1, 65536), help="MLP width (default %(default)s)")


@dataclass(kw_only=True)
class IDMInputs(DataOptions):
    """A trained IDM and the FDN whose features it was trained on."""

    fdn: Path = flag(type=Path, metavar="FDN.pt", first=True)
    idm: Path = flag(type=Path, metavar="IDM.pt", first=True)


@dataclass(kw_only=True)
class LabelIDMOptions(IDMInputs):
    """`legnav label idm`."""

    cameras: list[str] | None = _cameras("comma-separated cameras to label from (default: the human cameras)")


@dataclass(kw_only=True)
class LabelFlowOptions(LogInputs):
    """`legnav label flow`; an unset threshold is `flow_labels.FlowConfig`'s."""

    cameras: list[str] | None = _cameras("comma-separated cameras (default: the human cameras)")
    max_side: int = flag(
        default=128, type=Int(16, 4096), help=("downscale frames to this many pixels first (default %(default)s)")
    )
    stay_fraction: float | None = flag(
        default=None, type=Float(0, 1, lo_open=True), help=("median flow below this fraction of the width is STAY")
    )
    turn_ratio: float | None = flag(
        default=None, type=Float(0, 1000, lo_open=True), help=("a turn when shift > ratio x expansion")
    )
    progress: bool = _quiet()


@dataclass(kw_only=True)
class EvalFDNOptions(DataOptions):
    """`legnav eval fdn`, and with `all_states` its proxy metrics among all states."""

    fdn: Path | None = flag(
        default=None,
        type=Path,
        metavar="FDN.pt",
        first=True,
        help=("the FDN to evaluate (required, except with --pixels)"),
    )
    all_states: bool = flag(default=False, first=True, help="proxy metrics among all states (see above)")
    pixels: int | None = flag(
        default=None,
        type=Int(2, 256),
        metavar="N",
        first=True,
        help=("with --all-states: score NxN mean-centred unit-length pixels instead of --fdn"),
    )
    ridge: float | None = flag(
        default=None,
        type=Float(0, 1e6, lo_open=True),
        metavar="LAMBDA",
        first=True,
        help=("with --all-states: the probe's ridge strength (default: chosen on training episodes)"),
    )
    cameras: list[str] | None = _cameras("comma-separated gallery cameras (default: the training cameras)")
    query_camera: str | None = flag(
        default=None,
        help=(
            "query camera (default: the robot camera if the logs have it, else each gallery camera against the others)"
        ),
    )
    k: int = flag(default=50, type=Int(2, 100_000), help="candidates per retrieval (default %(default)s)")
    samples: int = flag(default=256, type=Int(1, 1_000_000), help="reconstruction samples (default %(default)s)")
    json: bool = _json()


@dataclass(kw_only=True)
class EvalIDMOptions(IDMInputs):
    """`legnav eval idm`."""

    cameras: list[str] | None = _cameras("comma-separated cameras (default: the IDM's training cameras)")
    json: bool = _json()


@dataclass(kw_only=True)
class EvalLabelsOptions(LogInputs):
    """`legnav eval labels`."""

    source: str | None = flag(default=None, help="only this source (gui, idm or flow)")
    json: bool = _json()
