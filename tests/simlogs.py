"""Sim-like logs for the replay tests (written with the real LogWriter, or collected from the real
simulation) and column access to the rerun recordings made of them."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from logfactory import T0_NS, jpeg_of
from rerun.chunk import RrdReader

from legnav.log import LogWriter, labels_path, read_steps
from legnav.schemas import Action, CameraSpec, LogKind, LogMetadata, Outcome, Role, Source, messages, topics

CAMERAS = ("robot", "head", "chest", "waist")
S = 1_000_000_000


def write_sim_log(
    path: Path, *, steps: int = 4, episodes: int = 2, lead_ns: int = 20_000_000, labels: bool = True
) -> Path:
    """A sim-like log: robot + 3 human cameras whose frames arrive `lead_ns` before
    their /step, /pose, /action (EXPERT, step 1 of each episode blocked), /episode
    start and end; and a labels sidecar where IDM disagrees at step 2."""
    rig = (CameraSpec("robot", Role.ROBOT, 0.3, 0.0, 32, 32),) + tuple(
        CameraSpec(c, Role.HUMAN, 0.6 + 0.3 * i, 5.0 * i, 32, 32) for i, c in enumerate(CAMERAS[1:])
    )
    k = 0
    with LogWriter(path, LogMetadata(kind=LogKind.SIM, rig=rig, world="test", seed=0)) as log:
        for e in range(episodes):
            t = T0_NS + k * S
            goal = (0.2 * steps, 0.1 * e, 0.0)
            log.write(
                topics.EPISODE,
                messages.episode(t, e, start=(0, 0, 0), goal=goal, goal_camera="chest", optimal_distance=steps),
                log_time_ns=t,
            )
            for i in range(steps):
                t = T0_NS + k * S
                for j, cam in enumerate(CAMERAS):
                    log.write_image(cam, t - lead_ns, jpeg_of(k * 10 + j))
                log.write(topics.STEP, messages.step(t, k), log_time_ns=t)
                log.write(topics.POSE, messages.pose_stamped(t, 0.2 * i, 0.1 * e, 0.3 * i), log_time_ns=t)
                action = Action.FORWARD if i % 2 == 0 else Action.LEFT
                log.write(
                    topics.ACTION, messages.nav_action(t, k, action, Source.EXPERT, blocked=i == 1), log_time_ns=t
                )
                k += 1
            t = T0_NS + k * S - S // 2
            outcome = Outcome.SUCCESS if e == 0 else Outcome.FAILURE
            log.write(
                topics.EPISODE,
                messages.episode(t, e, start=(0, 0, 0), goal=goal, steps_taken=steps, outcome=outcome),
                log_time_ns=t,
            )
    if labels:
        with LogWriter(labels_path(path), LogMetadata(kind=LogKind.LABELS)) as lab:
            for s in range(k):
                a = Action.RIGHT if s == 2 else (Action.FORWARD if (s % steps) % 2 == 0 else Action.LEFT)
                t = T0_NS + 10**12 + s
                lab.write(topics.ACTION, messages.nav_action(t, s, a, Source.IDM, confidence=0.8), log_time_ns=t)
    return path


class Rrd:
    """Column access to one recording of an .rrd, by entity path."""

    def __init__(self, path: Path, store: Any = None) -> None:
        self.reader = RrdReader(path)
        self.timelines: set[str] = set()
        rows: dict[str, list[dict[str, Any]]] = defaultdict(list)
        for chunk in self.reader.stream(store=store).to_chunks():
            batch = chunk.to_record_batch()
            self.timelines.update(chunk.timeline_names)
            names = [n for n in batch.schema.names if not n.startswith("rerun.")]
            for r in range(batch.num_rows):
                rows[chunk.entity_path].append(
                    {n: batch.column(n)[r].value if n == "log_time" else batch.column(n)[r].as_py() for n in names}
                )
        # rows of one entity in log-time order, whichever chunk holds them
        self.cols: dict[str, dict[str, list[Any]]] = defaultdict(lambda: defaultdict(list))
        for entity, entity_rows in rows.items():
            entity_rows.sort(key=lambda row: row.get("log_time") or 0)
            for row in entity_rows:
                for n, v in row.items():
                    self.cols[entity][n].append(v)

    def col(self, entity: str, name: str) -> list[Any]:
        return self.cols["/" + entity.strip("/")][name]


def collect_sim_log(out_dir: Path, *, steps: int = 12) -> Path:
    """One expert demo from the real simulation (`legnav sim demos`, all four cameras), with
    a stand-in labeller's sidecar (the expert's actions, 1 in 5 replaced) so the
    agreement lane has something to show."""
    from legnav.cli import main

    argv = [
        "sim",
        "demos",
        "--world",
        "navworld",
        "-n",
        "1",
        "--steps",
        str(steps),
        "--rig",
        "all",
        "--image-size",
        "128",
        "--quiet",
        "-o",
        str(out_dir),
    ]
    try:
        rc = main(argv)
    except SystemExit:
        rc = -1
    if rc != 0:
        raise ImportError("`legnav sim demos` is not available")
    log = sorted(out_dir.glob("*.mcap"))[0]
    rng = np.random.default_rng(0)
    t = 2_000_000_000 * 10**9
    with LogWriter(labels_path(log), LogMetadata(kind=LogKind.LABELS)) as lab:
        for step in read_steps(log, with_frames=False):
            own = step.action()
            if own is None:
                continue
            label = Action(int(rng.integers(5))) if rng.random() < 0.2 else own.action
            lab.write(
                topics.ACTION,
                messages.nav_action(t + step.index, step.index, label, Source.IDM, confidence=0.6),
                log_time_ns=t + step.index,
            )
    return log
