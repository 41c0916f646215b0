"""Checkpoints: one torch file per model holding its kind, config, step,
weights, optimiser state, data split and loss history, so `--resume` continues
exactly and evaluation knows which episodes were held out.

Written whole or not at all (`outputs.replacing`: serialised in memory, written
beside the target, renamed into place; a full disk, Ctrl-C or SIGTERM leave no
temporary file) and read with `weights_only=True`: a checkpoint is data, never code.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path
from typing import Any

import torch

from ... import __version__
from ...errors import CheckpointError, LogError
from ...outputs import replacing

FORMAT = 1


def save_checkpoint(path: str | Path, kind: str, payload: dict[str, Any]) -> Path:
    path = Path(path)
    data = {"kind": kind, "format": FORMAT, "legnav_version": __version__, **payload}
    buf = io.BytesIO()
    torch.save(data, buf)  # in memory: torch's own file writer hides the OSError of a full disk
    try:
        with replacing(path) as tmp:
            tmp.write_bytes(buf.getbuffer())
    except LogError as e:  # "PATH: cannot write: disk full (...)"
        raise CheckpointError(str(e)) from None
    return path


def load_checkpoint(path: str | Path, kind: str) -> dict[str, Any]:
    """The payload of a `kind` ("fdn", "idm") checkpoint; CheckpointError otherwise."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    with open(path, "rb") as f:
        if f.read(4) != b"PK\x03\x04":  # torch.save writes a zip archive
            raise CheckpointError(f"{path}: not a legnav checkpoint (not a torch file)")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:  # torch's many-line text about weights_only
        raise CheckpointError(
            f"{path}: not a legnav checkpoint (it holds objects other than tensors and plain data)"
        ) from None
    except Exception as e:  # zip and runtime errors of a damaged file
        raise CheckpointError(f"{path}: not a legnav checkpoint (torch cannot read it: {type(e).__name__})") from None
    if not isinstance(data, dict) or "kind" not in data:
        raise CheckpointError(f"{path}: not a legnav checkpoint (no 'kind' entry)")
    if data["kind"] != kind:
        raise CheckpointError(f"{path}: is a {data['kind'].upper()} checkpoint, expected {kind.upper()}")
    if data.get("format") != FORMAT:
        raise CheckpointError(f"{path}: checkpoint format {data.get('format')} (this legnav reads {FORMAT})")
    return data
