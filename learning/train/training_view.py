"""What a training run shows in rerun (`--rerun out.rrd`): loss curves on a
`step` timeline and, every so often, the paper's Figure 6 grid."""

from __future__ import annotations

from pathlib import Path

import numpy as np

FIGURE6_COLUMNS = ("I_i^p (state)", "I_j^q (perspective)", "I_i^q (target)", "R(F(I_i^p), P(I_j^q)) (prediction)")


class TrainingView:
    """A rerun recording saved to `path`; only rank 0 makes one."""

    def __init__(self, path: str | Path, *, application: str) -> None:
        import rerun as rr

        self._rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream(application)
        self.rec.save(str(self.path))
        self.rec.log(
            "fdn/figure6/columns",
            rr.TextDocument("Figure 6 columns, left to right: " + " | ".join(FIGURE6_COLUMNS)),
            static=True,
        )

    def scalars(self, step: int, values: dict[str, float]) -> None:
        self.rec.set_time("step", sequence=step)
        for name, value in values.items():
            self.rec.log(f"train/{name}", self._rr.Scalars(float(value)))

    def figure6(self, step: int, columns: list[np.ndarray]) -> None:
        """`columns`: four (B, S, S, 3) uint8 arrays in FIGURE6_COLUMNS order; rows are samples."""
        rows = [np.concatenate([c[b] for c in columns], axis=1) for b in range(columns[0].shape[0])]
        self.rec.set_time("step", sequence=step)
        self.rec.log("fdn/figure6", self._rr.Image(np.concatenate(rows, axis=0)))

    def close(self) -> None:
        self.rec.flush()
        disconnect = getattr(self.rec, "disconnect", None)
        if disconnect is not None:
            disconnect()
