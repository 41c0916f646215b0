"""A metric place map: places with lattice poses in one map frame, their views' features,
and the transitions they were built from (map_build.py makes one from logs).

    >>> pmap = PlaceMap.load("navworld.map.npz")
    >>> pmap.coords[0], pmap.features.shape      # (ix, iy, ih), (places, cameras, dim)
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import LegnavError, UsageError
from ...outputs import replacing
from .odometry import Odometry
from .view_model import CameraModel

MAP_FORMAT = 1


class MapError(LegnavError):
    """A map file that cannot be used."""


@dataclass
class PlaceMap:
    """Places with lattice poses in one map frame, their views' features, and transitions."""

    world: str
    cameras: list[str]
    coords: np.ndarray
    """(P, 3) int64 (ix, iy, ih) per place in the map frame."""
    features: np.ndarray
    """(P, C, D) float32 unit features per place and camera (zeros where `has_view` is False)."""
    has_view: np.ndarray
    """(P, C) bool."""
    edges: np.ndarray
    """(E, 4) int64: from place, action, to place, consistent (1) or not (0) with the coordinates."""
    feature_spec: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    true_poses: np.ndarray | None = None
    """(P, 3) float x, y, yaw from the logs' /pose, for diagnostics only (never used to navigate)."""
    depth: np.ndarray | None = None
    """(P, S*S) float16 distance along the reference camera's axis per pixel, from the rig's
    stereo (view_model.py); 0 where a place lacks the views. None: the map has no view model."""
    colour: np.ndarray | None = None
    """(P, S*S, 3) uint8 the reference camera's picture of each place, at the depth's size."""

    @property
    def odometry(self) -> Odometry:
        return Odometry.for_world(self.world)

    def __len__(self) -> int:
        return len(self.coords)

    def camera_model(self, name: str) -> CameraModel:
        """Camera `name` of the rig the map's logs were recorded with (height, pitch, field of
        view); a level camera with a 75 deg field of view where the map records none."""
        m = (self.info.get("camera_models") or {}).get(name)
        return CameraModel(*m) if m else CameraModel(0.0, 0.0, 75.0)

    # -- files ---------------------------------------------------------------------------

    def save(self, path: str | Path) -> Path:
        """Write one .npz whole or not at all (outputs.replacing: a failed save leaves no half map)."""
        path = Path(path)
        if path.suffix != ".npz":
            raise UsageError(f"{path}: a map is saved as .npz")
        meta = {
            "format": MAP_FORMAT,
            "world": self.world,
            "cameras": self.cameras,
            "feature_spec": self.feature_spec,
            "info": self.info,
        }
        arrays: dict[str, Any] = dict(
            coords=self.coords,
            features=self.features,
            has_view=self.has_view,
            edges=self.edges,
            meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
        )
        for name in ("true_poses", "depth", "colour"):
            if getattr(self, name) is not None:
                arrays[name] = getattr(self, name)
        with replacing(path) as tmp, open(tmp, "wb") as f:
            np.savez(f, **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "PlaceMap":
        path = Path(path)
        if not path.is_file():
            raise MapError(f"{path}: no such map file")
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(bytes(z["meta"]).decode())
                arrays = {k: z[k] for k in z.files if k != "meta"}
        except (OSError, ValueError, KeyError, json.JSONDecodeError) as e:
            raise MapError(f"{path}: not a legnav map ({type(e).__name__}: {e})") from None
        if meta.get("format") != MAP_FORMAT:
            raise MapError(f"{path}: map format {meta.get('format')!r}, this legnav reads {MAP_FORMAT}")
        try:
            pmap = cls(
                world=meta["world"],
                cameras=list(meta["cameras"]),
                coords=arrays["coords"],
                features=arrays["features"],
                has_view=arrays["has_view"],
                edges=arrays["edges"],
                feature_spec=meta.get("feature_spec", {}),
                info=meta.get("info", {}),
                true_poses=arrays.get("true_poses"),
                depth=arrays.get("depth"),
                colour=arrays.get("colour"),
            )
        except KeyError as e:
            raise MapError(f"{path}: map lacks {e}") from None
        P = len(pmap.coords)
        if (
            pmap.coords.shape != (P, 3)
            or pmap.features.shape[:2] != (P, len(pmap.cameras))
            or pmap.has_view.shape != (P, len(pmap.cameras))
            or pmap.edges.ndim != 2
            or P == 0
        ):
            raise MapError(f"{path}: map arrays disagree in shape (places {P}, cameras {len(pmap.cameras)})")
        d, col = pmap.depth, pmap.colour
        if (d is None) != (col is None) or (
            d is not None
            and col is not None
            and (d.ndim != 2 or len(d) != P or col.shape != (*d.shape, 3) or "view_reference" not in pmap.info)
        ):
            raise MapError(f"{path}: the map's view model (depth, colour, info.view_reference) is incomplete")
        return pmap
