"""The replay's blueprint, built as Arrow chunks (`blueprint.Layout.chunks`), is
what `rerun.blueprint` makes of the same layout: the same entities, components,
descriptors, types and values once the random ids are put aside."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import uuid

import pytest
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from legnav.replay._rerun import blueprint as bp
from legnav.replay._rerun.native import Recording

_CONTAINERS = {bp.HORIZONTAL: rrb.Horizontal, bp.VERTICAL: rrb.Vertical, bp.GRID: rrb.Grid}


def _sdk(node: bp.View | bp.Container) -> Any:
    """The same tree as `rerun.blueprint` objects."""
    if isinstance(node, bp.View):
        cls = {"2D": rrb.Spatial2DView, "StateTimeline": rrb.StateTimelineView, "TextLog": rrb.TextLogView}[
            node.view_class
        ]
        return cls(origin=node.origin, name=node.name, contents=list(node.contents))
    kw: dict[str, Any] = {"name": node.name}
    if node.row_shares is not None:
        kw["row_shares"] = list(node.row_shares)
    if node.column_shares is not None:
        kw["column_shares"] = list(node.column_shares)
    if node.grid_columns is not None:
        kw["grid_columns"] = node.grid_columns
    return _CONTAINERS[node.kind](*[_sdk(i) for i in node.items], **kw)


def _tree(path: Path) -> Any:
    """The blueprint store of an .rrd as a tree from the viewport down, ids replaced by their contents."""
    reader = RrdReader(path)
    (store,) = reader.blueprints()
    rows: dict[str, dict[str, Any]] = {}
    for chunk in reader.stream(store=store).to_chunks():
        batch = chunk.to_record_batch()
        assert sorted(f.name for f in batch.schema if f.metadata and f.metadata.get(b"rerun:kind") == b"index") == [
            "blueprint",
            "log_time",
        ]
        assert batch.column("blueprint").to_pylist() == [0]
        for f in batch.schema:
            meta = f.metadata or {}
            if meta.get(b"rerun:kind") != b"data":
                continue
            key = (f.name, meta.get(b"rerun:archetype"), meta.get(b"rerun:component_type"), str(f.type))
            rows.setdefault(chunk.entity_path, {})[key] = batch.column(f.name).to_pylist()[0]

    def node(entity: str) -> Any:
        fields = dict(rows[entity])
        for key, value in list(fields.items()):
            if key[0] == "ContainerBlueprint:contents":
                fields[key] = [node("/" + p) for p in value]
        if entity.startswith("/view/"):
            fields["contents"] = rows[entity + "/ViewContents"]
        return sorted(fields.items(), key=lambda kv: str(kv[0]))

    (root,) = rows["/viewport"].values()
    top = {k: v for k, v in rows.items() if not k.startswith(("/view/", "/container/", "/viewport"))}
    return node(f"/container/{uuid.UUID(bytes=bytes(root[0]))}"), sorted((k, sorted(v.items())) for k, v in top.items())


@pytest.mark.parametrize(
    "cameras",
    [
        {"robot": ["robot"], "human": ["head", "chest", "waist"]},
        {"human": ["gopro"]},
        {"robot": ["front", "rear"], "other": ["cam0"]},
        {},
    ],
)
def test_native_blueprint_equals_the_sdks(tmp_path: Path, cameras: dict[str, list[str]]) -> None:
    layout = bp.build_blueprint(cameras)
    ours = Recording(bp.APPLICATION_ID)
    ours.save(tmp_path / "ours.rrd", layout)
    ours.send_recording_name("x")
    ours.flush()
    ours.disconnect()
    sdk = rrb.Blueprint(
        _sdk(layout.root),
        rrb.TimePanel(timeline=layout.timeline),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )
    theirs = rr.RecordingStream(bp.APPLICATION_ID)
    theirs.save(tmp_path / "theirs.rrd", default_blueprint=sdk)
    theirs.send_recording_name("x")
    theirs.flush()
    theirs.disconnect()
    got, want = _tree(tmp_path / "ours.rrd"), _tree(tmp_path / "theirs.rrd")
    assert got == want


def test_layout_has_a_view_per_camera() -> None:
    layout = bp.build_blueprint({"robot": ["robot"], "human": ["head", "chest"]})
    origins = []

    def walk(n: Any) -> None:
        if isinstance(n, bp.View):
            origins.append(n.origin)
        else:
            for i in n.items:
                walk(i)

    walk(layout.root)
    assert sorted(origins) == sorted(
        ["cameras/robot/robot", "cameras/human/head", "cameras/human/chest", "map", "/", "events"]
    )
