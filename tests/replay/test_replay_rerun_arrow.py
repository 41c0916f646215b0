"""The replay's Arrow column builders (`rerun_arrow`) give exactly what rerun's own
archetype builders give for the same rows: the same component descriptors, types
and values, so sending them straight to the bindings changes nothing in a recording.
The same for the recording properties `rerun_native.Recording` sends."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import rerun as rr
from rerun._send_columns import build_column_args

from legnav.replay._rerun import arrow as rerun_arrow
from legnav.replay._rerun.columns import BUILDERS

_RNG = np.random.default_rng(7)
_ROWS = {
    "clear": {"recursive": [False, True, False]},
    "state": {"state": ["FORWARD", "LEFT (blocked)", "disagree: EXPERT=FORWARD IDM=RIGHT", "", "STAY"]},
    "text": {
        "text": ["step 0: EXPERT FORWARD p=0.70", "episode 1 FAILURE after 4 steps", "é ✓"],
        "level": ["INFO", "WARN", "DEBUG"],
    },
    "marker": {
        "position": [(0.2, -0.1), (-3.5, 7.25), (1e-3, 0.0), (0.0, 0.0)],
        "vector": [(0.125, 0.0), (0.0, -0.125), (-0.1, 0.05), (0.15, 0.0)],
        "color": [(255, 140, 0), (40, 200, 80), (150, 150, 150), (0, 0, 255)],
        "radius": [0.05, 0.06, 0.04, 0.05],
        "label": ["robot", "goal", "start", "robot"],
    },
    "strip": {
        "strip": [_RNG.normal(size=(n, 2)).astype(np.float32) for n in (1, 2, 7, 50, 3)],
        "color": [(255, 200, 60)] * 5,
        "radius": [0.02, 0.02, 0.03, 0.02, 0.02],
    },
    "box": {"half_size": [(2.3, 0.3)], "center": [(2.0, -1.5)], "color": [(90, 90, 90)], "radius": [0.01]},
    "scalar": {"value": [0.25, -9.81, 1e-6, 0.0, 3.5]},  # a gyro or accelerometer axis
}


def _key(descriptor: Any) -> tuple[Any, ...]:
    return (descriptor.component, descriptor.archetype, descriptor.component_type)


@pytest.mark.parametrize("kind", sorted(rerun_arrow.KINDS))
def test_arrow_columns_equal_reruns_builders(kind: str) -> None:
    rows = _ROWS[kind]
    n = len(next(iter(rows.values())))
    index = [rr.TimeColumn("step", sequence=np.arange(n))]
    _, want = build_column_args(index, BUILDERS[kind](rows))
    got = rerun_arrow.columns(kind, rows)
    assert [_key(d) for d in got] == [_key(d) for d in want]
    for (d, a), b in zip(got.items(), want.values()):
        assert a.type == b.type, d.component
        assert a.equals(b), (d.component, a.to_pylist()[:3], b.to_pylist()[:3])
        assert len(a) == n


def test_every_sent_kind_but_frames_has_an_arrow_builder() -> None:
    # the frames of the Python path (a rare fallback) keep rerun's builder
    assert set(BUILDERS) - rerun_arrow.KINDS == {"image"}


def test_properties_equal_reruns_any_values(tmp_path) -> None:
    from rerun.chunk import RrdReader

    from legnav.replay._rerun.native import Recording

    values = {"kind": "sim", "world": "navworld", "seed": "", "log": "/x/é.mcap"}
    ours = Recording("legnav-test")
    ours.save(tmp_path / "ours.rrd")
    ours.send_property("legnav", values)
    ours.flush()
    ours.disconnect()
    theirs = rr.RecordingStream("legnav-test")
    theirs.save(tmp_path / "theirs.rrd")
    theirs.send_property("legnav", rr.AnyValues(**values))
    theirs.flush()
    theirs.disconnect()

    def props(path) -> list[Any]:
        out = []
        for chunk in RrdReader(path).stream().to_chunks():
            if chunk.entity_path == "/__properties/legnav":
                assert chunk.is_static
                batch = chunk.to_record_batch()
                out += [
                    (f.name, str(f.type), dict(f.metadata or {}), batch.column(f.name).to_pylist())
                    for f in batch.schema
                    if not f.name.startswith("rerun.controls")
                ]
        return sorted(out, key=lambda x: x[0])

    got = props(tmp_path / "ours.rrd")
    assert [g[0] for g in got] == ["kind", "log", "world"]  # the empty seed is left out, as rerun does
    assert got == props(tmp_path / "theirs.rrd")


def test_flat_is_flatten() -> None:
    import pyarrow as pa

    from legnav.replay._rerun.rows import flat

    lists = pa.array([[1, 2], [], [3, 4, 5], [6]], pa.list_(pa.int64()))
    fixed = pa.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]], pa.list_(pa.float32(), 2))
    nested = pa.array([[[1, 2]], [[3], [4]], []], pa.list_(pa.list_(pa.int8())))
    with_null = pa.array([[1], None, [2, 3]], pa.list_(pa.int64()))
    for arr in (lists, fixed, nested, with_null):
        for part in (arr, arr.slice(1), arr.slice(1, 1), arr.slice(0, 0)):
            assert flat(part).equals(part.flatten()), (arr.type, part.offset, len(part))
