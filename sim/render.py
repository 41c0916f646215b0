"""Drawing a layout with PyBullet: one headless client per purpose, JPEG in and out.

A world keeps two clients. The *ego* client holds only the layout: every
lattice view (robot and human cameras) is rendered there, so a view is a pure
function of (state, camera) and can be cached — the agent's own body is never
in its first-person view, and the human demonstrator is not modelled. The
*overview* client adds the kinematic Laikago (and leaves ceilings out) for
third-person pictures: `sim snapshot`'s overview and top-down map, or any
external camera. TinyRenderer (CPU, deterministic) is the default; `egl` uses
the hardware renderer through pybullet's EGL plugin where a driver exists.
"""

from __future__ import annotations

import contextlib
import math
import tempfile
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..errors import UsageError
from .meshes import box_mesh, cylinder_mesh, mesh_obj
from .pybullet_session import connect, load_egl, pybullet, quiet_stdout
from .realism import SIM_JPEG_QUALITY, Lighting
from .realism import encode_jpeg as encode_realistic_jpeg
from .rig import View
from .robot import Laikago
from .scene import Layout, Solid
from .textures import texture_image

RENDERERS = ("tiny", "egl")
JPEG_QUALITY = SIM_JPEG_QUALITY
#: Lighting of every render (TinyRenderer's Phong terms).
AMBIENT, DIFFUSE = 0.6, 0.45
LIGHT = {
    "lightColor": [1.0, 1.0, 1.0],
    "lightAmbientCoeff": AMBIENT,
    "lightDiffuseCoeff": DIFFUSE,
    "lightSpecularCoeff": 0.0,
    "shadow": 0,
}


def check_renderer(renderer: str) -> str:
    if renderer not in RENDERERS:
        raise UsageError(f"--renderer must be one of {', '.join(RENDERERS)}, got {renderer!r}")
    return renderer


class SceneRenderer:
    """A PyBullet DIRECT client holding one layout (and optionally the robot)."""

    def __init__(
        self,
        layout: Layout,
        *,
        renderer: str = "tiny",
        with_robot: bool = False,
        overhead: bool = True,
        camera_height_m: float = 0.9,
    ) -> None:
        self.layout = layout
        self.renderer = check_renderer(renderer)
        self._p = pybullet()
        self.client = connect()
        try:
            if renderer == "egl":
                load_egl(self.client)
            self._bodies: list[int] = []
            with tempfile.TemporaryDirectory(prefix="legnav-scene-") as tmp:
                folder = Path(tmp)
                textures = {name: self._load_texture(folder, name, spec) for name, spec in layout.textures}
                for k, solid in enumerate(layout.solids):
                    if solid.overhead and not overhead:
                        continue
                    self._bodies.append(self._add_solid(folder / f"solid{k}.obj", solid, textures[solid.texture]))
            self.robot = Laikago(self.client, camera_height_m) if with_robot else None
            if self.robot is not None:
                self.hide_robot()
        except BaseException:
            self.close()
            raise
        self.renders = 0

    def _add_solid(self, path: Path, solid: Solid, texture: int) -> int:
        p, c = self._p, self.client
        if solid.shape == "box":
            mesh = box_mesh(solid.half, solid.tile_m)
        else:
            mesh = cylinder_mesh(solid.half[0], solid.half[2], solid.tile_m)
        path.write_text(mesh_obj(mesh))
        vs = p.createVisualShape(
            p.GEOM_MESH, fileName=str(path), meshScale=[1, 1, 1], rgbaColor=[*solid.tint, 1.0], physicsClientId=c
        )
        q = p.getQuaternionFromEuler([0.0, 0.0, solid.yaw_rad])
        body = p.createMultiBody(0, -1, vs, basePosition=list(solid.center), baseOrientation=q, physicsClientId=c)
        p.changeVisualShape(body, -1, textureUniqueId=texture, physicsClientId=c)
        return int(body)

    def _load_texture(self, folder: Path, name: str, spec: Any) -> int:
        path = folder / f"{name}.png"
        cv2.imwrite(str(path), cv2.cvtColor(texture_image(spec), cv2.COLOR_RGB2BGR))
        return int(self._p.loadTexture(str(path), physicsClientId=self.client))

    def place_robot(self, x_m: float, y_m: float, yaw_rad: float) -> None:
        if self.robot is None:
            raise RuntimeError("this SceneRenderer was built without the robot")
        self.robot.place(x_m, y_m, yaw_rad)

    def hide_robot(self) -> None:
        if self.robot is not None:
            self.robot.place(0.0, 0.0, 0.0)
            p, c = self._p, self.client
            for body in (self.robot.body, self.robot.mast, self.robot.camera):
                _, q = p.getBasePositionAndOrientation(body, physicsClientId=c)
                p.resetBasePositionAndOrientation(body, [0.0, 0.0, -100.0], q, physicsClientId=c)

    def render(self, view: View, width: int, height: int | None = None, lighting: Lighting | None = None) -> np.ndarray:
        """(height, width, 3) uint8 RGB of `view`, lit as `lighting` says (default: the layout's)."""
        p = self._p
        light, direction = dict(LIGHT), list(self.layout.light_direction)
        if lighting is not None and not lighting.neutral:
            a = math.radians(lighting.azimuth_deg)
            x, y, z = direction
            direction = [x * math.cos(a) - y * math.sin(a), x * math.sin(a) + y * math.cos(a), z]
            light["lightAmbientCoeff"] = AMBIENT * lighting.level
            light["lightDiffuseCoeff"] = DIFFUSE * lighting.level
        height = height or width
        vm = p.computeViewMatrix(list(view.eye), list(view.target), list(view.up), physicsClientId=self.client)
        pm = p.computeProjectionMatrixFOV(
            view.fov_deg, width / height, view.near_m, view.far_m, physicsClientId=self.client
        )
        kind = p.ER_TINY_RENDERER if self.renderer == "tiny" else p.ER_BULLET_HARDWARE_OPENGL
        with contextlib.nullcontext() if self.renderer == "tiny" else quiet_stdout():  # EGL prints its driver
            _, _, rgba, _, _ = p.getCameraImage(
                width,
                height,
                vm,
                pm,
                renderer=kind,
                flags=p.ER_NO_SEGMENTATION_MASK,
                lightDirection=direction,
                physicsClientId=self.client,
                **light,
            )
        self.renders += 1
        return np.ascontiguousarray(np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3])

    def top_down_view(self, margin_m: float = 0.3) -> tuple[View, float]:
        """A near-orthographic view straight down over the whole layout, and its
        half extent (m) on the longer axis. TinyRenderer has no orthographic
        projection, so the camera sits far above with a narrow field of view."""
        x0, y0, x1, y1 = self.layout.bounds
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        half = max(x1 - x0, y1 - y0) / 2 + margin_m
        height = 80.0
        fov = 2 * math.degrees(math.atan(half / height))
        view = View(
            eye=(cx, cy, height),
            target=(cx, cy, 0.0),
            up=(0.0, 1.0, 0.0),
            fov_deg=fov,
            near_m=height - 4.0,
            far_m=height + 1.0,
        )
        return view, half

    def close(self) -> None:
        if getattr(self, "client", None) is not None:
            try:
                with quiet_stdout():  # the EGL plugin says goodbye on stdout
                    self._p.disconnect(physicsClientId=self.client)
            except Exception:  # already gone (interpreter shutdown)
                pass
            self.client = None  # type: ignore[assignment]


def encode_jpeg(rgb: np.ndarray) -> bytes:
    """The sim's JPEG of an RGB image: quality 90 (of 100), full-resolution chroma (4:4:4: at
    64-128 px, 4:2:0 smears the colour of small salient objects). Same pixels give the same bytes."""
    return encode_realistic_jpeg(rgb, JPEG_QUALITY, chroma_420=False)


def decode_jpeg(data: bytes) -> np.ndarray:
    bgr = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError("not a decodable JPEG")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
