"""A place map in rerun: places on the top-down view at their map-frame poses.

Each place is a point coloured by its heading with a short arrow along it, each
transition a line (grey where the map agrees with its label, red where not), and,
when the logs had poses (the sim), the places' true positions beside them for a
visual check of the map (diagnostics only).
"""

from __future__ import annotations

import colorsys
import math
from pathlib import Path

import numpy as np

from .place_map import PlaceMap


def map_positions(pmap: PlaceMap) -> tuple[np.ndarray, np.ndarray]:
    """(P, 2) metres and (P,) yaw radians of every place in the map frame."""
    odo = pmap.odometry
    xy = pmap.coords[:, :2].astype(np.float64) * odo.cell_m
    yaw = pmap.coords[:, 2] * math.radians(odo.turn_deg)
    return xy, yaw


def show_map(pmap: PlaceMap, *, save: Path | None = None) -> None:
    """Send the map to a recording: an .rrd at `save`, else the native viewer."""
    import rerun as rr

    rr.init("legnav_map", spawn=False)
    if save is not None:
        rr.save(str(save))
    else:
        from ...replay.rerun_sinks import NativeViewer

        viewer = NativeViewer(instead="use --save MAP.rrd instead").open()
        rr.connect_grpc(viewer.url)
    xy, yaw = map_positions(pmap)
    n = pmap.odometry.n_headings
    colors = np.array(
        [[int(255 * c) for c in colorsys.hsv_to_rgb((h % n) / n, 0.8, 0.9)] for h in pmap.coords[:, 2]], dtype=np.uint8
    )
    rr.log("map/places", rr.Points2D(xy, colors=colors, radii=0.015), static=True)
    step = pmap.odometry.step_m * 0.4
    rr.log(
        "map/headings",
        rr.Arrows2D(origins=xy, vectors=np.stack([np.cos(yaw), np.sin(yaw)], 1) * step, colors=colors),
        static=True,
    )
    if len(pmap.edges):
        e = pmap.edges
        strips = np.stack([xy[e[:, 0]], xy[e[:, 2]]], axis=1)
        ok = e[:, 3].astype(bool)
        rr.log("map/transitions", rr.LineStrips2D(strips[ok], colors=[150, 150, 150], radii=0.003), static=True)
        if (~ok).any():
            rr.log("map/inconsistent", rr.LineStrips2D(strips[~ok], colors=[230, 40, 40], radii=0.005), static=True)
    if pmap.true_poses is not None:
        rr.log("truth/places", rr.Points2D(pmap.true_poses[:, :2], colors=[90, 90, 90], radii=0.01), static=True)
    rr.log("map/info", rr.TextDocument("\n".join(f"{k}: {v}" for k, v in pmap.info.items())), static=True)
    rr.disconnect()
