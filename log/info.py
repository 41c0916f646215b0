"""`legnav info`: what a log holds, as a table or as JSON."""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Any

from ..schemas import topics
from .reader import LogReader

#: A gap is an interval between consecutive messages of one topic longer than
#: this many times the topic's median interval (and at least GAP_MIN_S).
GAP_FACTOR = 3.0
GAP_MIN_S = 0.2


def log_info(path: str | Path) -> dict[str, Any]:
    """A JSON-ready summary of one log (scans message times, decodes nothing)."""
    with LogReader(path) as reader:
        times: dict[str, list[int]] = {t: [] for t in reader.topics()}
        for m in reader.messages():
            times.setdefault(m.topic, []).append(m.log_time_ns)
        meta = reader.metadata
        all_times = [t for ts in times.values() for t in ts]
        start = min(all_times) if all_times else 0
        end = max(all_times) if all_times else 0
        topic_rows = []
        for topic, typename in reader.topics().items():
            ts = sorted(times.get(topic, []))
            row: dict[str, Any] = {"topic": topic, "type": typename, "count": len(ts)}
            span_s = (ts[-1] - ts[0]) / 1e9 if len(ts) > 1 else 0.0
            row["rate_hz"] = round((len(ts) - 1) / span_s, 3) if span_s > 0 else None
            gaps = []
            if len(ts) > 2:
                dts = [b - a for a, b in zip(ts, ts[1:])]
                median = statistics.median(dts)
                limit = max(GAP_FACTOR * median, GAP_MIN_S * 1e9)
                gaps = [(a, b - a) for a, b in zip(ts, ts[1:]) if b - a > limit]
            row["gaps"] = [{"at_s": round((a - start) / 1e9, 3), "length_s": round(d / 1e9, 3)} for a, d in gaps]
            topic_rows.append(row)
        cameras = sorted({c for t in reader.topics() if (c := topics.camera_of(t))})
        info: dict[str, Any] = {
            "path": str(reader.path),
            "size_bytes": reader.path.stat().st_size,
            "complete": not reader.truncated,
            "kind": meta.kind.value if meta else None,
            "start_ns": start,
            "end_ns": end,
            "duration_s": round((end - start) / 1e9, 3),
            "message_count": len(all_times),
            "topics": topic_rows,
            "cameras": cameras,
            "rig": [c.to_json() for c in meta.rig] if meta else [],
            "metadata": reader.metadata_records,
            "undecodable_types": reader.undecodable(),
        }
        if reader.truncated:
            info["truncated_reason"] = reader.truncated_reason
        return info


def format_info(info: dict[str, Any]) -> str:
    """The readable table `legnav info` prints."""
    lines = [
        f"{info['path']}",
        f"  kind       {info['kind'] or '(not a legnav log)'}"
        + ("" if info["complete"] else "   ** TRUNCATED: run `legnav recover` **"),
        f"  duration   {info['duration_s']:.3f} s   messages {info['message_count']}   "
        f"size {_human_bytes(info['size_bytes'])}",
    ]
    rig = {c["name"]: c for c in info["rig"]}
    if info["cameras"] or rig:
        cams = []
        for name in sorted(set(info["cameras"]) | set(rig)):
            c = rig.get(name)
            cams.append(f"{name} ({c['role']}, {c['height_m']:.2f} m, pitch {c['pitch_deg']:.0f} deg)" if c else name)
        lines.append("  cameras    " + ", ".join(cams))
    rows = [("topic", "type", "count", "rate", "gaps")]
    for t in info["topics"]:
        rate = f"{t['rate_hz']:.2f} Hz" if t["rate_hz"] else "-"
        gaps = str(len(t["gaps"])) if t["gaps"] else "-"
        if t["gaps"]:
            longest = max(t["gaps"], key=lambda g: g["length_s"])
            gaps += f" (longest {longest['length_s']:.2f} s at {longest['at_s']:.2f} s)"
        rows.append((t["topic"], t["type"], str(t["count"]), rate, gaps))
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    for k, r in enumerate(rows):
        lines.append(
            "  " + "  ".join(c.ljust(widths[i]) if i != 2 else c.rjust(widths[i]) for i, c in enumerate(r)).rstrip()
        )
        if k == 0:
            lines.append("  " + "  ".join("-" * w for w in widths))
    for typename, why in info["undecodable_types"].items():
        lines.append(f"  not decodable: {typename}: {why}")
    for name, rec in info["metadata"].items():
        shown = {k: v for k, v in rec.items() if k != "rig"}
        lines.append(f"  metadata {name}: " + ", ".join(f"{k}={v}" for k, v in shown.items()))
    return "\n".join(lines)


def _human_bytes(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024  # type: ignore[assignment]
    return f"{n} B"
