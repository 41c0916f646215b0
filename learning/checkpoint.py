"""Checkpoints: one torch file per model holding its kind, config, step,
weights, optimiser state, data split and loss history, so `--resume` continues
exactly and evaluation knows which episodes were held out.

Written atomically (temporary file, then rename) and read with
`weights_only=True`: a checkpoint is data, never code.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from .. import __version__
from ..errors import CheckpointError

FORMAT = 1


def save_checkpoint(path: str | Path, kind: str, payload: dict[str, Any]) -> Path:
    path = Path(path)
    data = {"kind": kind, "format": FORMAT, "legnav_version": __version__, **payload}
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save(data, tmp)
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise CheckpointError(f"{path}: cannot write the checkpoint: {e.strerror}") from None
    return path


def load_checkpoint(path: str | Path, kind: str) -> dict[str, Any]:
    """The payload of a `kind` ("fdn", "idm") checkpoint; CheckpointError otherwise."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises pickle, zip and runtime errors for bad files
        raise CheckpointError(f"{path}: not a legnav checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(data, dict) or "kind" not in data:
        raise CheckpointError(f"{path}: not a legnav checkpoint (no 'kind' entry)")
    if data["kind"] != kind:
        raise CheckpointError(f"{path}: is a {data['kind'].upper()} checkpoint, expected {kind.upper()}")
    if data.get("format") != FORMAT:
        raise CheckpointError(f"{path}: checkpoint format {data.get('format')} (this legnav reads {FORMAT})")
    return data
