"""One sim episode as one log, in the shared conventions (docs/ARCHITECTURE.md, "Log conventions").

Deterministic clock: step k of episode e is stamped T0 + e * EPISODE_SPACING_S
+ k seconds and written at that log time, so equal arguments give equal
message payloads. Per step: `/step`, one `CompressedImage` per camera (the
world's cached JPEG), `/pose`; per action: `/action` stamped at its step
(blocked=True when the move failed); `/episode` at the start (RUNNING) and
at the end. Collectors use it with source EXPERT; the evaluation harness can
record policy rollouts with source POLICY and kind EVAL.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from ..log import LogWriter
from ..schemas import Action, LogKind, LogMetadata, Outcome, Source, messages, topics
from ..schemas.messages import NS_PER_S
from .lattice import State
from .realism import Realism, realism_metadata
from .rig import FOV_DEG
from .world import World

T0_S = 1_700_000_000
EPISODE_SPACING_S = 3600
MAX_EPISODE_STEPS = EPISODE_SPACING_S - 1


def episode_t0_ns(episode_index: int) -> int:
    return (T0_S + episode_index * EPISODE_SPACING_S) * NS_PER_S


class EpisodeRecorder:
    """Writes one episode of a world into one MCAP log. Use as a context manager."""

    def __init__(
        self,
        path: str | Path,
        world: World,
        cameras: Sequence[str],
        *,
        collector: str,
        episode_index: int,
        kind: LogKind = LogKind.SIM,
        extra: dict[str, str] | None = None,
        overwrite: bool = False,
        realism: Realism | None = None,
    ) -> None:
        self.world = world
        self.cameras = tuple(cameras)
        self.episode_index = episode_index
        self.t0_ns = episode_t0_ns(episode_index)
        meta = LogMetadata(
            kind=kind,
            rig=tuple(world.camera(c) for c in self.cameras),
            world=world.name,
            seed=world.seed,
            extra={
                "collector": collector,
                "episode": str(episode_index),
                "image_size": str(world.image_size),
                "renderer": world.renderer,
                "turn_deg": f"{world.turn_deg:g}",
                "step_m": f"{world.step_m:g}",
                **realism_metadata(realism),
                **(extra or {}),
            },
        )
        self.log = LogWriter(path, meta, overwrite=overwrite)
        self.frames = 0
        self.last_step = -1

    def stamp_ns(self, step_index: int) -> int:
        if not 0 <= step_index <= MAX_EPISODE_STEPS:
            raise ValueError(f"step index {step_index} outside 0..{MAX_EPISODE_STEPS}")
        return self.t0_ns + step_index * NS_PER_S

    def _write(self, topic: str, msg: object, t_ns: int) -> None:
        self.log.write(topic, msg, log_time_ns=t_ns)

    def episode(
        self,
        start: State,
        goal: State,
        *,
        step_index: int = 0,
        goal_camera: str = "",
        optimal_distance: int = 0,
        step_limit: int = 0,
        steps_taken: int = 0,
        outcome: Outcome = Outcome.RUNNING,
    ) -> None:
        """An `/episode` message: call at the start (RUNNING) and at the end."""
        t = self.stamp_ns(step_index)
        self._write(
            topics.EPISODE,
            messages.episode(
                t,
                self.episode_index,
                start=self.world.pose(start),
                goal=self.world.pose(goal),
                goal_camera=goal_camera,
                optimal_distance=optimal_distance,
                step_limit=step_limit,
                steps_taken=steps_taken,
                outcome=outcome,
            ),
            t,
        )

    def observe(
        self,
        step_index: int,
        state: State,
        *,
        frames: Callable[[str], bytes] | None = None,
        pose: tuple[float, float, float] | None = None,
    ) -> None:
        """`/step`, each camera's frame and `/pose` of step `step_index` at `state`; `frames`
        (camera -> JPEG) and `pose` (the carrier's true pose) where the realism moves them off
        the world's cached views of the lattice state."""
        t = self.stamp_ns(step_index)
        if self.last_step < 0:  # each camera's intrinsics once, before its first frame
            for cam in self.cameras:
                spec = self.world.camera(cam)
                self._write(
                    topics.camera_info_topic(cam),
                    messages.camera_info(
                        t,
                        cam,
                        spec.width or self.world.image_size,
                        spec.height or self.world.image_size,
                        spec.fov_deg or FOV_DEG,
                    ),
                    t,
                )
        self._write(topics.STEP, messages.step(t, step_index), t)
        for cam in self.cameras:  # the writer's fast CompressedImage path (same CDR bytes)
            data = frames(cam) if frames is not None else self.world.jpeg(state, cam)
            self.log.write_image(cam, t, data, frame_id=cam, log_time_ns=t)
            self.frames += 1
        self._write(topics.POSE, messages.pose_stamped(t, *(pose or self.world.pose(state))), t)
        self.last_step = step_index

    def act(
        self, step_index: int, action: Action, *, source: Source, blocked: bool = False, confidence: float = 1.0
    ) -> None:
        """`/action` taken from step `step_index`."""
        t = self.stamp_ns(step_index)
        self._write(
            topics.ACTION, messages.nav_action(t, step_index, action, source, confidence=confidence, blocked=blocked), t
        )

    def close(self) -> None:
        self.log.close()

    def __enter__(self) -> "EpisodeRecorder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
