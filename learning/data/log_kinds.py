"""Which logs a command may learn from or label, checked before any work: a random
walk is not a demonstration, and a log without a human camera is not a human
demonstration. The refusal says what was found and what is expected."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

from ...errors import LogError
from ...log import LogReader, expand_logs
from ...schemas import Role, topics

#: What a demonstration is, for the messages.
DEMONSTRATIONS = "demonstrations (`legnav sim demos`, `record`, `ingest`, or a driven robot run)"


def require_demonstrations(
    paths: Iterable[str | Path], *, command: str, human_camera: bool = False, cameras: Sequence[str] | None = None
) -> list[Path]:
    """The logs of `paths`; LogError naming the first that is a random walk (`sim walks`
    records its random actions with source EXPERT, and `collector: walks` in its
    metadata), or, with `human_camera` and no `cameras` chosen, whose recorded
    cameras are all robot cameras."""
    logs = expand_logs(paths)
    for log in logs:
        with LogReader(log) as reader:
            meta = reader.metadata
            seen = {c for t in reader.topics() if (c := topics.camera_of(t))}
        if meta is None:
            continue
        if meta.extra.get("collector") == "walks":
            raise LogError(
                log,
                f"is a random walk (`legnav sim walks`: random actions, recorded as EXPERT), "
                f"not a demonstration; {command} expects {DEMONSTRATIONS}",
            )
        rig = [c for c in meta.rig if c.name in seen]
        if human_camera and not cameras and rig and not any(c.role == Role.HUMAN for c in rig):
            found = ", ".join(f"{c.name} ({c.role.value})" for c in rig)
            raise LogError(
                log,
                f"has no human camera (it has {found}); {command} labels human "
                f"demonstrations: pass --cameras to label these cameras anyway",
            )
    return logs
