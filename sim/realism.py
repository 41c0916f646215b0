"""The realism layer: what a real camera, a real person and a real robot add to the exact sim.

The exact sim renders the same pixels for the same pose and moves the robot exactly one
lattice cell per command. Neither holds in the world, and a chain that leans on either
breaks there. A `Realism` is a set of seeded knobs, each off by default:

| knob | what it models | unit |
|---|---|---|
| `noise` | sensor noise, per pixel per frame (Gaussian) | grey levels (sigma) |
| `gain` | exposure / gain per camera device (log-normal, fixed per device) | sigma of log gain |
| `white_balance` | per-channel gain per camera device | sigma of log gain |
| `jpeg_min`, `jpeg_max` | each device's JPEG quality (uniform), with 4:2:0 chroma when set | 1..100 |
| `light_azimuth` | time of day: the light's direction turns about the vertical per recording | deg (sigma) |
| `light_level` | ... and its level (ambient and diffuse scaled by 1 + U(-x, x)) | fraction |
| `person_offset` | the person stands off the cell centre (AR(1) path: continuous between steps) | m (sigma) |
| `person_heading` | ... and faces off the lattice heading | deg (sigma) |
| `sway` | the rig pitches and rolls as people walk, per frame | deg (sigma) |
| `slip` | a robot move that does nothing | probability |
| `turn_error` | a turn over- or under-shoots (Gaussian, per turn) | deg (sigma) |
| `turn_bias` | ... and a per-episode scale error of every turn, U(-x, x) | fraction |
| `step_error` | a step's length and sideways error (Gaussian) | m (sigma) |
| `blur` | motion blur on the robot camera in the frame after a move | px at 128 px |
| `goal_jpeg` | the goal photo saved once more as a 4:2:0 JPEG at this quality | 1..100 |

Profiles: `exact` (every knob off: today's sim, byte for byte) and `real` (a documented
mix, `PROFILES["real"]`). A spec names a profile and overrides knobs:
`real`, `exact`, `exact,slip=0.1`, `real,noise=6,seed=3`. The spec is recorded in each log's
metadata (`realism`) so a log says how it was made.

Randomness: every draw comes from a stream keyed by (seed, purpose, ...) so the same spec,
world and episode give the same pixels and poses in any process.
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from dataclasses import dataclass, fields

import numpy as np

from ..errors import UsageError

#: Stream purposes (the second element of every key).
STREAM_DEVICE, STREAM_LIGHT, STREAM_PERSON, STREAM_ROBOT, STREAM_FRAME = 1, 2, 3, 4, 5


@dataclass(frozen=True)
class Realism:
    """Seeded realism knobs (module docstring); all zero is the exact sim."""

    seed: int = 0
    noise: float = 0.0
    gain: float = 0.0
    white_balance: float = 0.0
    jpeg_min: int = 0
    """0: the sim's own encoder (quality 90, 4:4:4); else each device's quality in [jpeg_min, jpeg_max], 4:2:0."""
    jpeg_max: int = 0
    light_azimuth: float = 0.0
    light_level: float = 0.0
    person_offset: float = 0.0
    person_heading: float = 0.0
    sway: float = 0.0
    slip: float = 0.0
    turn_error: float = 0.0
    turn_bias: float = 0.0
    step_error: float = 0.0
    blur: float = 0.0
    goal_jpeg: int = 0
    """The goal photo saved once more as a JPEG at this quality with 4:2:0 chroma, as a user saves
    a phone photo (0: as its device wrote it)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise UsageError(f"--realism {f.name}={v!r}: must be a finite number >= 0")
        if self.slip > 1:
            raise UsageError(f"--realism slip={self.slip}: a probability, 0..1")
        if self.jpeg_min or self.jpeg_max:
            if not (1 <= self.jpeg_min <= self.jpeg_max <= 100):
                raise UsageError(
                    f"--realism jpeg_min={self.jpeg_min},jpeg_max={self.jpeg_max}: "
                    "need 1 <= jpeg_min <= jpeg_max <= 100"
                )
        if self.goal_jpeg > 100:
            raise UsageError(f"--realism goal_jpeg={self.goal_jpeg}: a JPEG quality, 1..100")
        if self.light_level >= 1:
            raise UsageError(f"--realism light_level={self.light_level}: a fraction below 1")

    # -- naming ------------------------------------------------------------------------------

    @property
    def is_exact(self) -> bool:
        """Every knob off: the sim's cached lattice renders and exact moves."""
        return all(getattr(self, f.name) == 0 for f in fields(self) if f.name != "seed")

    @property
    def robot_exact(self) -> bool:
        """No knob touches the robot: its frames are the world's cached views, its moves exact."""
        return not (self.photometric or self.lighting or self.actuation)

    @property
    def person_exact(self) -> bool:
        """No knob touches a person's frames (demonstrations, the goal photo's capture)."""
        return not (self.photometric or self.lighting or self.person)

    @property
    def photometric(self) -> bool:
        return bool(self.noise or self.gain or self.white_balance or self.jpeg_max or self.blur)

    @property
    def lighting(self) -> bool:
        return bool(self.light_azimuth or self.light_level)

    @property
    def person(self) -> bool:
        return bool(self.person_offset or self.person_heading or self.sway)

    @property
    def actuation(self) -> bool:
        return bool(self.slip or self.turn_error or self.turn_bias or self.step_error)

    def spec(self) -> str:
        """The canonical spec: the nearest profile, then the knobs that differ from it."""
        best, diff = "exact", _diff(self, PROFILES["exact"])
        for name, prof in PROFILES.items():
            d = _diff(self, prof)
            if len(d) < len(diff):
                best, diff = name, d
        return ",".join([best, *(f"{k}={_fmt(v)}" for k, v in diff)])

    def to_json(self) -> dict[str, float | int | str]:
        return {"spec": self.spec(), **dataclasses.asdict(self)}


def _fmt(v: float) -> str:
    return f"{v:g}"


def _diff(a: Realism, b: Realism) -> list[tuple[str, float]]:
    return [(f.name, getattr(a, f.name)) for f in fields(a) if getattr(a, f.name) != getattr(b, f.name)]


PROFILES: dict[str, Realism] = {
    "exact": Realism(),
    #: A mild mix of everything: a few grey levels of noise, devices a few percent apart in
    #: gain and white balance, 4:2:0 JPEG at 70-95, the light turning ~30 deg and +-15 %
    #: between recordings, a person ~3 cm / ~3 deg off the lattice with ~1.5 deg of sway, one
    #: robot move in ten slipping, turns ~2 deg off with a +-5 % scale error, steps ~1 cm off,
    #: and a 2 px smear on the robot camera after each move.
    "real": Realism(
        noise=3.0,
        gain=0.08,
        white_balance=0.04,
        jpeg_min=70,
        jpeg_max=95,
        light_azimuth=30.0,
        light_level=0.15,
        person_offset=0.03,
        person_heading=3.0,
        sway=1.5,
        slip=0.1,
        turn_error=2.0,
        turn_bias=0.05,
        step_error=0.01,
        blur=2.0,
    ),
}

_KNOBS = {f.name: f.type for f in fields(Realism)}


def parse_realism(text: str | Realism | None) -> Realism:
    """`real`, `exact`, `exact,slip=0.1`, `real,noise=6,seed=3`, or `slip=0.1` (on exact)."""
    if text is None:
        return PROFILES["exact"]
    if isinstance(text, Realism):
        return text
    parts = [p.strip() for p in str(text).split(",") if p.strip()]
    base = PROFILES["exact"]
    if parts and "=" not in parts[0]:
        name = parts.pop(0)
        if name not in PROFILES:
            raise UsageError(f"--realism {text!r}: unknown profile {name!r} (profiles: {', '.join(PROFILES)})")
        base = PROFILES[name]
    values: dict[str, float | int] = {}
    for p in parts:
        key, sep, val = p.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in _KNOBS:
            raise UsageError(f"--realism {text!r}: {p!r} is not KNOB=VALUE with a knob of {', '.join(_KNOBS)}")
        try:
            num = float(val)
        except ValueError:
            raise UsageError(f"--realism {text!r}: {key}={val!r} is not a number") from None
        values[key] = int(num) if key in ("seed", "jpeg_min", "jpeg_max", "goal_jpeg") else num
    return dataclasses.replace(base, **values)  # type: ignore[arg-type]


def realism_metadata(realism: Realism | None) -> dict[str, str]:
    """What a log's `legnav` metadata records of its realism: the canonical spec and the seed."""
    r = realism or PROFILES["exact"]
    return {"realism": r.spec(), "realism_seed": str(r.seed)}


def realism_of(extra: dict[str, str]) -> Realism:
    """The realism a log's metadata records (exact for logs made before it was recorded)."""
    spec = extra.get("realism", "exact")
    seed = extra.get("realism_seed")
    r = parse_realism(spec)
    return dataclasses.replace(r, seed=int(seed)) if seed is not None else r


def realism_flag(text: str) -> Realism:
    """argparse type of `--realism`: a bad spec is one line and exit 2."""
    import argparse

    try:
        return parse_realism(text)
    except UsageError as e:
        msg = str(e).removeprefix(f"--realism {text!r}: ").removeprefix("--realism ")
        raise argparse.ArgumentTypeError(msg) from None


REALISM_HELP = (
    "realism profile and knobs: exact (the deterministic sim), real (noise, JPEG, light, a person "
    "off the lattice, slips, turn errors, blur), or PROFILE,KNOB=VALUE,... e.g. exact,slip=0.1 "
    "(docs/REALISM.md lists the knobs)"
)


def stream(realism: Realism, purpose: int, *key: int | str) -> np.random.Generator:
    """The random stream of one purpose and key (strings hashed stably)."""
    ints = [int(k) if not isinstance(k, str) else zlib.crc32(k.encode()) for k in key]
    return np.random.default_rng([realism.seed, purpose, *ints])


# -- cameras -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CameraLook:
    """One camera device's fixed photometric character."""

    gain: float = 1.0
    balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    quality: int = 0
    """JPEG quality with 4:2:0 chroma; 0: the sim's encoder."""


def camera_look(realism: Realism, device: str) -> CameraLook:
    """The look of the device named `device` (e.g. 'demo/head', 'robot/robot', 'goal/<episode>')."""
    rng = stream(realism, STREAM_DEVICE, device)
    gain = float(np.exp(rng.normal(0.0, realism.gain))) if realism.gain else 1.0
    bal = (
        tuple(float(x) for x in np.exp(rng.normal(0.0, realism.white_balance, 3)))
        if realism.white_balance
        else (1.0, 1.0, 1.0)
    )
    q = int(rng.integers(realism.jpeg_min, realism.jpeg_max + 1)) if realism.jpeg_max else 0
    return CameraLook(gain, bal, q)  # type: ignore[arg-type]


def motion_blur(rgb: np.ndarray, length_px: float, horizontal: bool) -> np.ndarray:
    """A linear smear of `length_px` pixels along one image axis (a turn smears sideways, a
    step's gait bob up and down)."""
    import cv2

    n = int(round(length_px))
    if n < 2:
        return rgb
    k = np.zeros((n, n), np.float32)
    if horizontal:
        k[n // 2, :] = 1.0 / n
    else:
        k[:, n // 2] = 1.0 / n
    return cv2.filter2D(rgb, -1, k, borderType=cv2.BORDER_REFLECT)


def photograph(realism: Realism, rgb: np.ndarray, look: CameraLook, rng: np.random.Generator) -> bytes:
    """The JPEG a real camera of `look` would write of the exact render `rgb` (the sim's own
    encoding, 4:4:4 at quality 90, for a device without a quality of its own)."""
    img = rgb
    if look.gain != 1.0 or look.balance != (1.0, 1.0, 1.0) or realism.noise:
        f = rgb.astype(np.float32) * (look.gain * np.array(look.balance, np.float32))
        if realism.noise:
            f += np.asarray(rng.normal(0.0, realism.noise, f.shape), np.float32)
        img = np.clip(np.rint(f), 0, 255).astype(np.uint8)
    if not look.quality:
        return encode_jpeg(img, SIM_JPEG_QUALITY, chroma_420=False)
    return encode_jpeg(img, look.quality, chroma_420=True)


#: The sim's own JPEG quality (sim/render.py encodes every cached view with it, 4:4:4).
SIM_JPEG_QUALITY = 90


def encode_jpeg(rgb: np.ndarray, quality: int, *, chroma_420: bool) -> bytes:
    """Baseline JPEG of an RGB image at `quality`: 4:2:0 chroma as almost every camera and library
    writes it, or full-resolution 4:4:4 (the sim's: at 64-128 px 4:2:0 smears small objects'
    colour). Same pixels give the same bytes (libjpeg is deterministic)."""
    import cv2

    params = [
        cv2.IMWRITE_JPEG_QUALITY,
        int(quality),
        cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
        cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420 if chroma_420 else cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444,
    ]
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise RuntimeError("cv2.imencode failed to encode a JPEG")
    return buf.tobytes()


# -- light -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Lighting:
    """A time of day: the light turned about the vertical and scaled."""

    azimuth_deg: float = 0.0
    level: float = 1.0

    @property
    def neutral(self) -> bool:
        return self.azimuth_deg == 0.0 and self.level == 1.0


def sample_lighting(realism: Realism, *key: int | str) -> Lighting:
    if not realism.lighting:
        return Lighting()
    rng = stream(realism, STREAM_LIGHT, *key)
    return Lighting(
        float(rng.normal(0.0, realism.light_azimuth)),
        float(1.0 + rng.uniform(-realism.light_level, realism.light_level)),
    )


# -- the person ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Offset:
    """A camera carrier's pose off its lattice pose, and its rig's sway."""

    dx_m: float = 0.0
    dy_m: float = 0.0
    dyaw_deg: float = 0.0
    pitch_deg: float = 0.0
    roll_deg: float = 0.0

    @property
    def zero(self) -> bool:
        return self == Offset()


def person_path(realism: Realism, steps: int, *key: int | str, smooth: float = 0.7) -> list[Offset]:
    """Offsets of a person's steps 0..steps-1: an AR(1) path (each step keeps `smooth` of the
    last offset), so the person drifts continuously rather than jumping about the cell centre."""
    if not realism.person:
        return [Offset()] * steps
    rng = stream(realism, STREAM_PERSON, *key)
    out: list[Offset] = []
    o = rng.normal(0.0, 1.0, 3)
    fresh = math.sqrt(1.0 - smooth * smooth)
    for _ in range(steps):
        sway = rng.normal(0.0, realism.sway, 2) if realism.sway else np.zeros(2)
        out.append(
            Offset(
                float(o[0] * realism.person_offset),
                float(o[1] * realism.person_offset),
                float(o[2] * realism.person_heading),
                float(sway[0]),
                float(sway[1]),
            )
        )
        o = smooth * o + fresh * rng.normal(0.0, 1.0, 3)
    return out


# -- the robot's moves ---------------------------------------------------------------------------


@dataclass(frozen=True)
class MoveOutcome:
    """What a commanded move did to the true pose."""

    pose: tuple[float, float, float]
    slipped: bool


def actuate(
    realism: Realism,
    pose: tuple[float, float, float],
    nominal: tuple[float, float, float],
    action_kind: str,
    rng: np.random.Generator,
    turn_scale: float = 1.0,
) -> MoveOutcome:
    """The true pose after a move whose exact outcome would be `pose` + `nominal` (dx, dy, dyaw),
    `action_kind` one of 'step', 'turn', 'stay'."""
    x, y, yaw = pose
    dx, dy, dyaw = nominal
    if action_kind == "stay":
        return MoveOutcome(pose, False)
    if realism.slip and rng.random() < realism.slip:
        return MoveOutcome(pose, True)
    if action_kind == "turn":
        dyaw = dyaw * turn_scale + math.radians(rng.normal(0.0, realism.turn_error) if realism.turn_error else 0.0)
    elif realism.step_error:
        n = math.hypot(dx, dy)
        if n > 0:
            along, side = rng.normal(0.0, realism.step_error, 2)
            ux, uy = dx / n, dy / n
            dx, dy = dx + along * ux - side * uy, dy + along * uy + side * ux
    return MoveOutcome((x + dx, y + dy, yaw + dyaw), False)


def turn_scale(realism: Realism, rng: np.random.Generator) -> float:
    """One episode's turn scale error (a robot whose turns all over- or under-shoot alike)."""
    return float(1.0 + rng.uniform(-realism.turn_bias, realism.turn_bias)) if realism.turn_bias else 1.0


def blur_for(realism: Realism, action_kind: str, image_size: int) -> tuple[float, bool]:
    """(length in px, horizontal) of the smear in the frame after a move of `action_kind`."""
    if not realism.blur or action_kind == "stay":
        return 0.0, True
    scale = image_size / 128.0
    return (realism.blur * scale, True) if action_kind == "turn" else (realism.blur * scale * 0.75, False)


def wrap_yaw(yaw: float) -> float:
    y = math.remainder(yaw, 2 * math.pi)
    return y + 2 * math.pi if y <= -math.pi else y
