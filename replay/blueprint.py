"""The rerun layout of a replayed log, and the entity paths it refers to.

One image panel per camera (human cameras grouped, the robot's apart), a
top-down map, the action lanes with their sources, the episode outcome and an
event log. `rerun_replay` logs to exactly the paths named here.
"""

from __future__ import annotations

from collections.abc import Sequence

import rerun.blueprint as rrb

from ..schemas import Role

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


def build_blueprint(cameras: dict[str, Sequence[str]]) -> rrb.Blueprint:
    """Layout for a role -> camera names mapping (`human`, `robot`, `other`).

    Left: robot camera(s) over the map. Right: the human cameras in a grid
    (and any others). Bottom: action/outcome lanes beside the event log.
    """
    robot = [rrb.Spatial2DView(origin=camera_entity(Role.ROBOT.value, c), name=f"robot: {c}") for c in cameras.get(Role.ROBOT.value, ())]
    human = [rrb.Spatial2DView(origin=camera_entity(Role.HUMAN.value, c), name=f"human: {c}") for c in cameras.get(Role.HUMAN.value, ())]
    other = [rrb.Spatial2DView(origin=camera_entity(OTHER, c), name=c) for c in cameras.get(OTHER, ())]
    top_down = rrb.Spatial2DView(origin=MAP, name="map (top-down, +x right, +y up)")

    left = rrb.Vertical(*robot, top_down, row_shares=[1] * len(robot) + [1.3]) if robot else top_down
    right_parts: list[rrb.Container | rrb.View] = []
    if human:
        right_parts.append(rrb.Grid(*human, name="human cameras", grid_columns=2 if len(human) > 1 else 1))
    if other:
        right_parts.append(rrb.Grid(*other, name="other cameras", grid_columns=2 if len(other) > 1 else 1))
    upper = rrb.Horizontal(left, *right_parts) if right_parts else left
    lanes = rrb.StateTimelineView(origin="/", contents=[f"{ACTIONS}/**", f"{OUTCOME}"], name="actions by source, labeller agreement, outcome")
    events = rrb.TextLogView(origin=EVENTS, name="events (click to jump)")
    lower = rrb.Horizontal(lanes, events, column_shares=[3, 2])
    return rrb.Blueprint(
        rrb.Vertical(upper, lower, row_shares=[3, 1]),
        rrb.TimePanel(timeline=STEP),
        # the views need the room; both panels open with one click
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )
