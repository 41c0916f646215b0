"""Triangle meshes with texture coordinates for the layout's solids.

PyBullet's own GEOM_BOX maps a texture once per shape; building the faces here
lets a texture repeat every `tile_m` metres, so a wall's bricks and a floor's
tiles keep their real size whatever the solid's size.
"""

from __future__ import annotations

import math

Mesh = tuple[list[list[float]], list[int], list[list[float]], list[list[float]]]
"""(vertices, indices, uvs, normals), in the solid's own frame."""

#: (normal, u axis, v axis) of each box face; u x v = normal, so faces wind
#: counter-clockwise seen from outside.
_FACES = (
    ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    ((-1, 0, 0), (0, -1, 0), (0, 0, 1)),
    ((0, 1, 0), (-1, 0, 0), (0, 0, 1)),
    ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
    ((0, 0, 1), (1, 0, 0), (0, 1, 0)),
    ((0, 0, -1), (1, 0, 0), (0, -1, 0)),
)


def box_mesh(half: tuple[float, float, float], tile_m: float | None) -> Mesh:
    """Six quads; texture repeats every tile_m metres (None: once per face)."""
    verts: list[list[float]] = []
    idx: list[int] = []
    uvs: list[list[float]] = []
    normals: list[list[float]] = []
    for n, a, b in _FACES:
        ea = sum(abs(a[i]) * half[i] for i in range(3))  # half length along u
        eb = sum(abs(b[i]) * half[i] for i in range(3))
        c = [n[i] * half[i] for i in range(3)]
        su = 1.0 if tile_m is None else 2 * ea / tile_m
        sv = 1.0 if tile_m is None else 2 * eb / tile_m
        base = len(verts)
        for ku, kv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            verts.append([c[i] + ku * a[i] * ea + kv * b[i] * eb for i in range(3)])
            uvs.append([(ku + 1) / 2 * su, (kv + 1) / 2 * sv])
            normals.append([float(v) for v in n])
        idx += [base, base + 1, base + 2, base, base + 2, base + 3]
    return verts, idx, uvs, normals


def cylinder_mesh(radius: float, half_height: float, tile_m: float | None, segments: int = 16) -> Mesh:
    """An upright cylinder: `segments` side quads plus two fan caps."""
    verts: list[list[float]] = []
    idx: list[int] = []
    uvs: list[list[float]] = []
    normals: list[list[float]] = []
    circumference = 2 * math.pi * radius
    su = 1.0 if tile_m is None else circumference / tile_m
    sv = 1.0 if tile_m is None else 2 * half_height / tile_m
    for k in range(segments + 1):
        t = 2 * math.pi * k / segments
        cx, cy = math.cos(t), math.sin(t)
        for z, v in ((-half_height, 0.0), (half_height, sv)):
            verts.append([radius * cx, radius * cy, z])
            uvs.append([su * k / segments, v])
            normals.append([cx, cy, 0.0])
    for k in range(segments):
        a, b, c, d = 2 * k, 2 * k + 2, 2 * k + 3, 2 * k + 1
        idx += [a, b, c, a, c, d]
    cap_scale = 1.0 if tile_m is None else 2 * radius / tile_m
    for z, nz in ((half_height, 1.0), (-half_height, -1.0)):
        centre = len(verts)
        verts.append([0.0, 0.0, z])
        uvs.append([0.5 * cap_scale, 0.5 * cap_scale])
        normals.append([0.0, 0.0, nz])
        for k in range(segments):
            t = 2 * math.pi * k / segments
            verts.append([radius * math.cos(t), radius * math.sin(t), z])
            uvs.append([(0.5 + 0.5 * math.cos(t)) * cap_scale, (0.5 + 0.5 * math.sin(t)) * cap_scale])
            normals.append([0.0, 0.0, nz])
        for k in range(segments):
            p, q = centre + 1 + k, centre + 1 + (k + 1) % segments
            idx += [centre, p, q] if nz > 0 else [centre, q, p]
    return verts, idx, uvs, normals


def mesh_obj(mesh: Mesh) -> str:
    """Wavefront OBJ text of a mesh (positions, texture coordinates, normals).

    Both renderers load meshes from OBJ files; the EGL plugin cannot draw
    meshes passed as vertex lists (it crashes), TinyRenderer draws both alike.
    """
    verts, idx, uvs, normals = mesh
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in verts]
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in uvs]
    lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in normals]
    for k in range(0, len(idx), 3):
        a, b, c = (i + 1 for i in idx[k : k + 3])
        lines.append(f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}")
    return "\n".join(lines) + "\n"
