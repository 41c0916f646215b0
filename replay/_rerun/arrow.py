"""The replay's archetype columns built straight in Arrow, for `ColumnBatcher`.

rerun's column builders (`rr.LineStrips2D.columns(...)` and the like) validate
and convert their input in Python, ~150-400 µs a call; a 10 000-step log sends
~1 100 batches (one per trajectory piece and its clear, two per episode), so
they cost about half a second, and importing them costs another half (all of
rerun's Python layer). Here the same arrays are built with pyarrow from the
batcher's lists, with the component descriptors and Arrow types rerun's own
builders give (`LAYOUTS`; `tests/replay/test_replay_rerun_arrow.py` checks
descriptors, types and values against them, so a rerun upgrade that changes
one fails there), become the chunks `rr.send_columns` would make, and go to
rerun a span's worth at a time.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pyarrow as pa

from .native import ChunkInternal, ComponentDescriptor

#: (descriptor, Arrow list type) of each column of a kind, in rerun's order.
Layout = list[tuple[Any, pa.ListType]]

_VEC2 = pa.list_(pa.field("item", pa.float32(), nullable=False), 2)
_STRIP = pa.list_(pa.field("item", _VEC2, nullable=False))
_COLOR, _RADIUS, _TEXT, _POS = (
    (pa.uint32(), "Color"),
    (pa.float32(), "Radius"),
    (pa.string(), "Text"),
    (_VEC2, "Position2D"),
)

_Components = list[tuple[str, tuple[pa.DataType, str]]]
#: Per kind, its archetypes' components in rerun's order: (name, (Arrow value type, component type)).
_SPEC: dict[str, list[tuple[str, _Components]]] = {
    "clear": [("Clear", [("is_recursive", (pa.bool_(), "ClearIsRecursive"))])],
    "scalar": [("Scalars", [("scalars", (pa.float64(), "Scalar"))])],
    "state": [("StateChange", [("state", _TEXT)])],
    "text": [("TextLog", [("text", _TEXT), ("level", (pa.string(), "TextLogLevel"))])],
    "marker": [
        ("Points2D", [("positions", _POS), ("radii", _RADIUS), ("colors", _COLOR), ("labels", _TEXT)]),
        ("Arrows2D", [("vectors", (_VEC2, "Vector2D")), ("origins", _POS), ("radii", _RADIUS), ("colors", _COLOR)]),
    ],
    "strip": [("LineStrips2D", [("strips", (_STRIP, "LineStrip2D")), ("radii", _RADIUS), ("colors", _COLOR)])],
    "box": [
        ("Boxes2D", [("half_sizes", (_VEC2, "HalfSize2D")), ("centers", _POS), ("colors", _COLOR), ("radii", _RADIUS)])
    ],
}


def _layout(groups: list[tuple[str, _Components]]) -> Layout:
    return [
        (
            ComponentDescriptor(
                f"{arch}:{name}", archetype=f"rerun.archetypes.{arch}", component_type=f"rerun.components.{ctype}"
            ),
            pa.list_(dtype),
        )
        for arch, components in groups
        for name, (dtype, ctype) in components
    ]


LAYOUTS: dict[str, Layout] = {kind: _layout(spec) for kind, spec in _SPEC.items()}


_OFFSETS: dict[int, pa.Array] = {}
_CONSTANT: dict[tuple[Any, ...], pa.Array] = {}
_CACHE_ROWS = 4096  # batches are at most the batcher's max_rows (512): the caches stay small


def _one_per_row(values: pa.Array, list_type: pa.ListType) -> pa.Array:
    """Each value as its own one-element list (how rerun batches one instance per row)."""
    n = len(values)
    offsets = _OFFSETS.get(n)
    if offsets is None:
        offsets = pa.array(np.arange(n + 1, dtype=np.int32))
        if n <= _CACHE_ROWS:
            _OFFSETS[n] = offsets
    return pa.ListArray.from_arrays(offsets, values, type=list_type)


def _constant(name: str, values: list[Any], list_type: pa.ListType, build: Callable[[list[Any]], pa.Array]) -> pa.Array:
    """A column whose rows all hold one value (a trajectory's colour and radius), built once per length."""
    n = len(values)
    if n == 0 or n > _CACHE_ROWS or values.count(values[0]) != n:
        return _one_per_row(build(values), list_type)
    key = (name, values[0], n)  # (a pyarrow type hashes slowly: the name stands for it)
    got = _CONSTANT.get(key)
    if got is None:
        got = _CONSTANT[key] = _one_per_row(build(values), list_type)
    return got


def _f32(values: Sequence[Any]) -> np.ndarray:
    return np.asarray(values, dtype=np.float32)


def _vec2(values: Any, list_type: pa.ListType) -> pa.Array:
    flat = pa.array(np.asarray(values, dtype=np.float32).reshape(-1))
    return _one_per_row(pa.FixedSizeListArray.from_arrays(flat, type=list_type.value_type), list_type)


def _rgba(colors: Sequence[tuple[int, int, int]]) -> np.ndarray:
    """RGB tuples as rerun's packed 0xRRGGBBAA, opaque."""
    c = np.asarray(colors, dtype=np.uint32).reshape(-1, 3)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | np.uint32(0xFF)


def _strips(strips: Sequence[np.ndarray], list_type: pa.ListType) -> pa.Array:
    """One line strip (an (n, 2) array) per row."""
    strip_type = list_type.value_type  # list<fixed_size_list<float, 2>>
    lengths = np.fromiter((len(s) for s in strips), dtype=np.int32, count=len(strips))
    offsets = np.zeros(len(strips) + 1, dtype=np.int32)
    np.cumsum(lengths, out=offsets[1:])
    flat = (
        pa.array(np.concatenate(strips).astype(np.float32, copy=False).reshape(-1))
        if len(strips)
        else pa.array([], pa.float32())
    )
    points = pa.FixedSizeListArray.from_arrays(flat, type=strip_type.value_type)
    return _one_per_row(pa.ListArray.from_arrays(pa.array(offsets), points, type=strip_type), list_type)


def _values(kind: str, f: dict[str, list[Any]]) -> dict[str, Callable[[pa.ListType], pa.Array]]:
    """Per component identifier, how to build its column from the rows' fields."""
    if kind == "clear":
        return {
            "Clear:is_recursive": lambda t: _constant("recursive", f["recursive"], t, lambda v: pa.array(v, pa.bool_()))
        }
    if kind == "scalar":
        return {"Scalars:scalars": lambda t: _one_per_row(pa.array(np.asarray(f["value"], dtype=np.float64)), t)}
    if kind == "state":
        return {"StateChange:state": lambda t: _one_per_row(pa.array(f["state"], pa.string()), t)}
    if kind == "text":
        return {
            "TextLog:text": lambda t: _one_per_row(pa.array(f["text"], pa.string()), t),
            "TextLog:level": lambda t: _one_per_row(pa.array(f["level"], pa.string()), t),
        }
    if kind == "marker":
        radii = _f32(f["radius"])
        colors = pa.array(_rgba(f["color"]))
        return {
            "Points2D:positions": lambda t: _vec2(f["position"], t),
            "Points2D:radii": lambda t: _one_per_row(pa.array(radii), t),
            "Points2D:colors": lambda t: _one_per_row(colors, t),
            "Points2D:labels": lambda t: _one_per_row(pa.array(f["label"], pa.string()), t),
            "Arrows2D:vectors": lambda t: _vec2(f["vector"], t),
            "Arrows2D:origins": lambda t: _vec2(f["position"], t),
            "Arrows2D:radii": lambda t: _one_per_row(pa.array(radii / 5), t),
            "Arrows2D:colors": lambda t: _one_per_row(colors, t),
        }
    if kind == "strip":
        return {
            "LineStrips2D:strips": lambda t: _strips(f["strip"], t),
            "LineStrips2D:radii": lambda t: _constant("strip radius", f["radius"], t, lambda v: pa.array(_f32(v))),
            "LineStrips2D:colors": lambda t: _constant("strip color", f["color"], t, lambda v: pa.array(_rgba(v))),
        }
    if kind == "box":
        return {
            "Boxes2D:half_sizes": lambda t: _vec2(f["half_size"], t),
            "Boxes2D:centers": lambda t: _vec2(f["center"], t),
            "Boxes2D:colors": lambda t: _one_per_row(pa.array(_rgba(f["color"])), t),
            "Boxes2D:radii": lambda t: _one_per_row(pa.array(_f32(f["radius"])), t),
        }
    raise KeyError(kind)


#: The kinds built here; others (frames of the Python path) keep rerun's builders.
KINDS = frozenset(LAYOUTS)


def columns(kind: str, f: dict[str, list[Any]]) -> dict[Any, pa.Array]:
    """descriptor -> Arrow column of `kind`'s rows, as rerun's builder for the kind makes them."""
    build = _values(kind, f)
    return {descriptor: build[descriptor.component](list_type) for descriptor, list_type in LAYOUTS[kind]}


def chunk(entity: str, timelines: dict[str, pa.Array], components: dict[Any, pa.Array]) -> Any:
    """The chunk `rr.send_columns` would send for these columns (as `rr.Chunk.from_columns`
    makes it); no timelines: a static chunk (as `rr.log(..., static=True)`)."""
    return ChunkInternal.from_columns(entity, timelines, components)
