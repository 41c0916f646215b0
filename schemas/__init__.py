"""Shared schemas: message types, topics, enums and the log metadata record.

Every other package takes its message types from here.
"""

from . import cdr, messages, topics
from .enums import LABEL_PRIORITY, NO_ACTION, OWN_SOURCES, REVERSE_ACTION, Action, LogKind, Outcome, Role, Source
from .metadata import RECORD_NAME, SCHEMA_VERSION, CameraSpec, LogMetadata
from .typestore import deserialize, msg_class, schema_text, serialize, typestore

__all__ = [
    "LABEL_PRIORITY",
    "OWN_SOURCES",
    "NO_ACTION",
    "RECORD_NAME",
    "REVERSE_ACTION",
    "SCHEMA_VERSION",
    "Action",
    "CameraSpec",
    "LogKind",
    "LogMetadata",
    "Outcome",
    "Role",
    "Source",
    "cdr",
    "deserialize",
    "messages",
    "msg_class",
    "schema_text",
    "serialize",
    "topics",
    "typestore",
]
