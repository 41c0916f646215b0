"""The replay's archetype columns built straight in Arrow, for `ColumnBatcher`.

rerun's column builders (`rr.LineStrips2D.columns(...)` and the like) validate
and convert their input in Python, ~150-400 µs a call; a 10 000-step log sends
~1 100 batches (one per trajectory piece and its clear, two per episode), so
they cost about half a second. Here the same arrays are built with pyarrow
from the batcher's lists, with the component descriptors and Arrow types that
rerun's own builders give (taken from them once per kind, so a rerun upgrade
that changes a type changes ours too; `tests/test_replay_rerun_arrow.py`
checks the arrays are equal), become the chunks `rr.send_columns` would make,
and go to rerun a span's worth at a time.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pyarrow as pa
import rerun_bindings

#: (descriptor, Arrow list type) of each column of a kind, in rerun's order.
Layout = list[tuple[Any, pa.ListType]]

_LAYOUTS: dict[str, Layout] = {}

#: A small row of each kind, to ask rerun's builders for their columns.
_EXAMPLES: dict[str, dict[str, list[Any]]] = {
    "clear": {"recursive": [False]},
    "state": {"state": ["FORWARD"]},
    "text": {"text": ["step 0"], "level": ["INFO"]},
    "marker": {"position": [(0.0, 0.0)], "vector": [(0.1, 0.0)], "color": [(1, 2, 3)], "radius": [0.05], "label": ["robot"]},
    "strip": {"strip": [np.zeros((2, 2), dtype=np.float32)], "color": [(1, 2, 3)], "radius": [0.02]},
}


def layout(kind: str, reference: Callable[[dict[str, list[Any]]], Any]) -> Layout:
    """The columns rerun's builder `reference` makes for `kind`, cached."""
    got = _LAYOUTS.get(kind)
    if got is None:
        got = _LAYOUTS[kind] = [(c.component_descriptor(), c.as_arrow_array().type) for c in reference(_EXAMPLES[kind])]
    return got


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
    flat = pa.array(np.concatenate(strips).astype(np.float32, copy=False).reshape(-1)) if len(strips) else pa.array([], pa.float32())
    points = pa.FixedSizeListArray.from_arrays(flat, type=strip_type.value_type)
    return _one_per_row(pa.ListArray.from_arrays(pa.array(offsets), points, type=strip_type), list_type)


def _values(kind: str, f: dict[str, list[Any]]) -> dict[str, Callable[[pa.ListType], pa.Array]]:
    """Per component identifier, how to build its column from the rows' fields."""
    if kind == "clear":
        return {"Clear:is_recursive": lambda t: _constant("recursive", f["recursive"], t, lambda v: pa.array(v, pa.bool_()))}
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
    raise KeyError(kind)


#: The kinds built here; others (frames of the Python path) keep rerun's builders.
KINDS = frozenset(_EXAMPLES)


def columns(kind: str, f: dict[str, list[Any]], reference: Callable[[dict[str, list[Any]]], Any]) -> dict[Any, pa.Array]:
    """descriptor -> Arrow column of `kind`'s rows, as rerun's builder `reference` makes them."""
    build = _values(kind, f)
    return {descriptor: build[descriptor.component](list_type) for descriptor, list_type in layout(kind, reference)}


def chunk(entity: str, timelines: dict[str, pa.Array], components: dict[Any, pa.Array]) -> Any:
    """The chunk `rr.send_columns` would send for these columns (as `rr.Chunk.from_columns` makes it)."""
    return rerun_bindings.ChunkInternal.from_columns(entity, timelines, components)


def send(rec: Any, chunks: list[Any]) -> None:
    """Chunks to `rec` in one call: one release of the GIL for all, where a
    `send_arrow_chunk` each waited to take it back ~1 100 times a long log."""
    if chunks:
        rerun_bindings.send_chunks(chunks, recording=rec.to_native())
