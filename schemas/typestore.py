"""The one typestore: rosbags' ROS2_HUMBLE plus `legnav_msgs` from `msg/*.msg`.

Every package takes message types, CDR (de)serialisation and the ros2msg schema
text from here, so a log written anywhere reads the same everywhere.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

MSG_DIR = Path(__file__).with_name("msg")
PACKAGE = "legnav_msgs"


def legnav_types() -> dict[str, Any]:
    """Parsed `legnav_msgs` definitions, keyed by full type name."""
    types: dict[str, Any] = {}
    for path in sorted(MSG_DIR.glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"{PACKAGE}/msg/{path.stem}"))
    return types


@functools.cache
def typestore() -> Typestore:
    """ROS2_HUMBLE with legnav_msgs registered (built once per process)."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(legnav_types())
    return store


@functools.cache
def schema_text(typename: str) -> bytes:
    """The ros2msg schema for `typename`: its definition, then each dependency
    after a line of 80 `=` and `MSG: pkg/Type`, the way rosbag2 writes it."""
    text, _ = typestore().generate_msgdef(typename, ros_version=2)
    return text.encode()


def msg_class(typename: str) -> Any:
    """The dataclass rosbags generated for `typename`."""
    return typestore().types[typename]


def serialize(msg: Any, typename: str) -> bytes:
    return bytes(typestore().serialize_cdr(msg, typename))


def deserialize(data: bytes | memoryview, typename: str) -> Any:
    return typestore().deserialize_cdr(data, typename)
