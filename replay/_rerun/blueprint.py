"""The rerun layout of a replayed log, and the entity paths it refers to.

One image panel per camera (human cameras grouped, the robot's apart), a
top-down map, the action lanes with their sources, the episode outcome and an
event log. `rerun_replay` logs to exactly the paths named here.

The layout is a small tree (`View`, `Container`, `Layout`) that becomes rerun's
blueprint chunks in Arrow (`Layout.chunks`), the ones `rerun.blueprint` would
log for the same tree (`tests/replay/test_replay_blueprint.py` checks it against
`rerun.blueprint`): building them with the SDK would import all of rerun's
Python layer (~0.5 s of CPU) for twenty rows.
"""

from __future__ import annotations

import time
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import pyarrow as pa

from ...schemas import Role
from .native import ChunkInternal, ComponentDescriptor

APPLICATION_ID = "legnav"

#: Entity paths (one place, shared by the replayer, the blueprint and the tests).
CAMERAS = "cameras"
MAP = "map"
TRAJECTORY = "map/trajectory"
ROBOT = "map/robot"
GOAL = "map/goal"
START = "map/start"
MAP_EXTENT = "map/extent"
ACTIONS = "actions"
AGREEMENT = "actions/agreement"
OUTCOME = "episode/outcome"
EVENTS = "events"
#: `telemetry/<camera>/{gyro,accel}/{x,y,z}`: a camera's own IMU as time series.
TELEMETRY = "telemetry"

#: Timelines: MCAP log time (timestamp), step index and episode index (sequences).
LOG_TIME = "log_time"
STEP = "step"
EPISODE = "episode"

#: Group of cameras that are in no rig (logs from other tools).
OTHER = "other"


def camera_entity(role: str, camera: str) -> str:
    """`cameras/<role>/<camera>`: the role in the path groups the tree the way the layout does."""
    return f"{CAMERAS}/{role}/{camera}"


def action_entity(source: str) -> str:
    return f"{ACTIONS}/{source.lower()}"


#: rerun's enum values (`rerun.blueprint.components.ContainerKind`, `PanelState`).
HORIZONTAL, VERTICAL, GRID = 2, 3, 4
COLLAPSED = 2


@dataclass
class _Part:
    """A view or container: its blueprint entity is `<PREFIX>/<random id>`."""

    PREFIX: ClassVar[str] = ""
    id: uuid.UUID = field(default_factory=uuid.uuid4, kw_only=True)

    @property
    def path(self) -> str:
        return f"{self.PREFIX}/{self.id}"


@dataclass
class View(_Part):
    """A view: its class (`2D`, `StateTimeline`, `TextLog`), origin, title and query."""

    PREFIX: ClassVar[str] = "view"
    view_class: str
    origin: str
    name: str
    contents: tuple[str, ...] = ("$origin/**",)


@dataclass
class Container(_Part):
    """A container of views and containers (`HORIZONTAL`, `VERTICAL` or `GRID`)."""

    PREFIX: ClassVar[str] = "container"
    kind: int
    items: Sequence["View | Container"]
    name: str | None = None
    row_shares: Sequence[float] | None = None
    column_shares: Sequence[float] | None = None
    grid_columns: int | None = None


@dataclass
class Layout:
    """The whole blueprint: the root container, the time panel's timeline, collapsed panels."""

    root: Container
    timeline: str
    collapsed: tuple[str, ...] = ("blueprint_panel", "selection_panel")

    def chunks(self) -> list[Any]:
        """One chunk per blueprint entity, at `blueprint` = 0 and the wall clock
        (the timelines of the SDK's blueprint stream)."""
        times = {"blueprint": pa.array([0], pa.int64()), "log_time": pa.array([time.time_ns()], pa.timestamp("ns"))}
        out: list[Any] = []

        def put(entity: str, archetype: str, components: list[tuple[str, str, pa.DataType, list[Any] | None]]) -> None:
            cols = {
                ComponentDescriptor(
                    f"{archetype}:{name}", archetype=_archetype(archetype), component_type=ctype
                ): pa.array([values], pa.list_(dtype))
                for name, ctype, dtype, values in components
                if values is not None
            }
            out.append(ChunkInternal.from_columns(f"/{entity}", times, cols))

        def walk(node: View | Container) -> None:
            if isinstance(node, View):
                put(
                    f"{node.path}/ViewContents",
                    "ViewContents",
                    [("query", "rerun.blueprint.components.QueryExpression", pa.string(), list(node.contents))],
                )
                put(
                    node.path,
                    "ViewBlueprint",
                    [
                        ("class_identifier", "rerun.blueprint.components.ViewClass", pa.string(), [node.view_class]),
                        ("display_name", "rerun.components.Name", pa.string(), [node.name]),
                        ("space_origin", "rerun.blueprint.components.ViewOrigin", pa.string(), [node.origin]),
                    ],
                )
                return
            for item in node.items:
                walk(item)
            put(
                node.path,
                "ContainerBlueprint",
                [
                    ("container_kind", "rerun.blueprint.components.ContainerKind", pa.uint8(), [node.kind]),
                    ("display_name", "rerun.components.Name", pa.string(), None if node.name is None else [node.name]),
                    (
                        "contents",
                        "rerun.blueprint.components.IncludedContent",
                        pa.string(),
                        [item.path for item in node.items],
                    ),
                    (
                        "col_shares",
                        "rerun.blueprint.components.ColumnShare",
                        pa.float32(),
                        None if node.column_shares is None else list(node.column_shares),
                    ),
                    (
                        "row_shares",
                        "rerun.blueprint.components.RowShare",
                        pa.float32(),
                        None if node.row_shares is None else list(node.row_shares),
                    ),
                    (
                        "grid_columns",
                        "rerun.blueprint.components.GridColumns",
                        pa.uint32(),
                        None if node.grid_columns is None else [node.grid_columns],
                    ),
                ],
            )

        walk(self.root)
        put(
            "viewport",
            "ViewportBlueprint",
            [("root_container", "rerun.blueprint.components.RootContainer", _UUID, [self.root.id.bytes])],
        )
        put(
            "time_panel",
            "TimePanelBlueprint",
            [("timeline", "rerun.blueprint.components.TimelineName", pa.string(), [self.timeline])],
        )
        for panel in self.collapsed:
            put(panel, "PanelBlueprint", [("state", "rerun.blueprint.components.PanelState", pa.uint8(), [COLLAPSED])])
        return out


_UUID = pa.list_(pa.field("item", pa.uint8(), nullable=False), 16)


def _archetype(name: str) -> str:
    return f"rerun.blueprint.archetypes.{name}"


def build_blueprint(cameras: Mapping[str, Sequence[str]], telemetry: Sequence[str] = ()) -> Layout:
    """Layout for a role -> camera names mapping (`human`, `robot`, `other`).

    Left: robot camera(s) over the map. Right: the human cameras in a grid
    (and any others). Bottom: action/outcome lanes beside the event log.
    """
    robot = [View("2D", camera_entity(Role.ROBOT.value, c), f"robot: {c}") for c in cameras.get(Role.ROBOT.value, ())]
    human = [View("2D", camera_entity(Role.HUMAN.value, c), f"human: {c}") for c in cameras.get(Role.HUMAN.value, ())]
    other = [View("2D", camera_entity(OTHER, c), c) for c in cameras.get(OTHER, ())]
    top_down = View("2D", MAP, "map (top-down, +x right, +y up)")

    left: View | Container = (
        Container(VERTICAL, [*robot, top_down], row_shares=[1] * len(robot) + [1.3]) if robot else top_down
    )
    right_parts: list[View | Container] = []
    if human:
        right_parts.append(Container(GRID, human, name="human cameras", grid_columns=2 if len(human) > 1 else 1))
    if telemetry:  # each camera's gyro and accelerometer, beside the pictures, on their log-time timeline
        plots = [
            View("TimeSeries", f"{TELEMETRY}/{c}/{what}", f"{c}: {what} ({unit})")
            for c in telemetry
            for what, unit in (("gyro", "rad/s"), ("accel", "m/s²"))
        ]
        right_parts.append(Container(GRID, plots, name="camera telemetry", grid_columns=2))
    if other:
        right_parts.append(Container(GRID, other, name="other cameras", grid_columns=2 if len(other) > 1 else 1))
    upper = Container(HORIZONTAL, [left, *right_parts]) if right_parts else left
    lanes = View(
        "StateTimeline", "/", "actions by source, labeller agreement, outcome", contents=(f"{ACTIONS}/**", f"{OUTCOME}")
    )
    events = View("TextLog", EVENTS, "events (click to jump)")
    lower = Container(HORIZONTAL, [lanes, events], column_shares=[3, 2])
    # the views need the room; both side panels open with one click
    return Layout(Container(VERTICAL, [upper, lower], row_shares=[3, 1]), timeline=STEP)
