"""The enums every log shares. Values equal the constants in `msg/NavAction.msg`."""

from __future__ import annotations

import enum


class Action(enum.IntEnum):
    """The five discrete actions of the paper (Section III)."""

    FORWARD = 0
    BACKWARD = 1
    LEFT = 2
    RIGHT = 3
    STAY = 4

    @classmethod
    def parse(cls, text: str) -> "Action":
        try:
            return cls[text.strip().upper()]
        except KeyError:
            names = ", ".join(a.name.lower() for a in cls)
            raise ValueError(f"unknown action {text!r} (expected one of {names})") from None


#: NavAction.action value that retracts an earlier label (GUI undo).
NO_ACTION = 255


class Source(enum.IntEnum):
    """Who chose an action. Labels (GUI, IDM, FLOW) live in `<log>.labels.mcap`.

    The log's own sources: EXPERT is the simulator's choice, the planner's optimal
    action in `sim demos` and a uniformly random one in `sim walks` (whose metadata
    says `collector: walks`: not a demonstration, and refused as one); TELEOP a
    person's key on the link; POLICY the autonomy's command on the link."""

    EXPERT = 0
    TELEOP = 1
    POLICY = 2
    GUI = 3
    IDM = 4
    FLOW = 5

    @classmethod
    def parse(cls, text: str) -> "Source":
        try:
            return cls[text.strip().upper()]
        except KeyError:
            names = ", ".join(s.name.lower() for s in cls)
            raise ValueError(f"unknown action source {text!r} (expected one of {names})") from None


#: The action that undoes each action (moves keep the heading, so they reverse exactly).
REVERSE_ACTION: dict[Action, Action] = {
    Action.FORWARD: Action.BACKWARD,
    Action.BACKWARD: Action.FORWARD,
    Action.LEFT: Action.RIGHT,
    Action.RIGHT: Action.LEFT,
    Action.STAY: Action.STAY,
}

#: The sources of an action a log itself records (what was done), as against labels.
OWN_SOURCES: tuple[Source, ...] = (Source.EXPERT, Source.TELEOP, Source.POLICY)

#: Label sources in the order a reader prefers them (docs/ARCHITECTURE.md, "Log conventions":
#: a person's label over the IDM's over optical flow's).
LABEL_PRIORITY: tuple[Source, ...] = (Source.GUI, Source.IDM, Source.FLOW)


class Role(str, enum.Enum):
    """Whose point of view a camera gives."""

    HUMAN = "human"
    ROBOT = "robot"


class Outcome(enum.IntEnum):
    """Episode outcome (msg/Episode.msg)."""

    RUNNING = 0
    SUCCESS = 1
    FAILURE = 2
    ABORTED = 3


class LogKind(str, enum.Enum):
    """What produced a log (the `kind` of the `legnav` metadata record)."""

    HUMAN = "human"
    SIM = "sim"
    ROBOT = "robot"
    EVAL = "eval"
    LABELS = "labels"
