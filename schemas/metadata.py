"""The `legnav` metadata record every log carries (MCAP metadata, str -> str)."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

from .enums import LogKind, Role
from .topics import check_camera_name

#: Bump when a message definition or a metadata field changes meaning.
SCHEMA_VERSION = 1
RECORD_NAME = "legnav"


@dataclasses.dataclass(frozen=True)
class CameraSpec:
    """One camera of a rig: its name, whose view it gives, and how it is mounted."""

    name: str
    role: Role
    height_m: float = 0.0
    """Mounting height above the floor."""
    pitch_deg: float = 0.0
    """Downward tilt; positive looks down."""
    width: int = 0
    height: int = 0
    fov_deg: float = 0.0

    def __post_init__(self) -> None:
        check_camera_name(self.name)
        object.__setattr__(self, "role", Role(self.role))

    def to_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["role"] = self.role.value
        return d


@dataclasses.dataclass(frozen=True)
class LogMetadata:
    """Kind, rig, world and seed of a log; written once at its start."""

    kind: LogKind
    rig: tuple[CameraSpec, ...] = ()
    world: str = ""
    seed: int | None = None
    schema_version: int = SCHEMA_VERSION
    software_version: str = ""
    extra: dict[str, str] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "kind", LogKind(self.kind))
        object.__setattr__(self, "rig", tuple(self.rig))
        if not self.software_version:
            from .. import __version__

            object.__setattr__(self, "software_version", __version__)

    def camera(self, name: str) -> CameraSpec | None:
        return next((c for c in self.rig if c.name == name), None)

    def cameras(self, role: Role | None = None) -> list[str]:
        return [c.name for c in self.rig if role is None or c.role == role]

    def to_record(self) -> dict[str, str]:
        rec = dict(self.extra)
        rec.update(
            kind=self.kind.value,
            schema_version=str(self.schema_version),
            software_version=self.software_version,
            world=self.world,
            seed="" if self.seed is None else str(self.seed),
            rig=json.dumps([c.to_json() for c in self.rig]),
        )
        return rec

    @classmethod
    def from_record(cls, rec: dict[str, str]) -> "LogMetadata":
        """Parse a record; raises ValueError naming the bad field."""
        known = {"kind", "schema_version", "software_version", "world", "seed", "rig"}
        try:
            kind = LogKind(rec.get("kind", ""))
        except ValueError:
            raise ValueError(f"metadata 'kind' is {rec.get('kind')!r}") from None
        try:
            rig = tuple(CameraSpec(**c) for c in json.loads(rec.get("rig") or "[]"))
        except (TypeError, ValueError) as e:
            raise ValueError(f"metadata 'rig' is not a valid rig: {e}") from None
        seed = rec.get("seed", "")
        return cls(
            kind=kind,
            rig=rig,
            world=rec.get("world", ""),
            seed=int(seed) if seed else None,
            schema_version=int(rec.get("schema_version") or 0),
            software_version=rec.get("software_version", "") or "unknown",
            extra={k: v for k, v in rec.items() if k not in known},
        )
