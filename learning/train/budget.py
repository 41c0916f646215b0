"""A training loop's budget: a step count, a wall-clock limit, a CPU-time limit.

Budgeted runs (`legnav demo`, `legnav experiment`) give a loop a huge step count
and a time limit, so anything measured in steps (a progress bar, a learning-rate
schedule) has to follow the time instead, or the bar shows "0 %, 33 h left" and
a cosine schedule over a million steps never anneals. `Budget.fraction` is how
far the loop is through whichever bound ends it first; `LoopBar` shows that.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from ...progress import progress_bar


@dataclass
class Budget:
    """Steps and optional time limits of one loop, with its clocks started at creation."""

    steps: int
    wall_limit_s: float | None = None
    cpu_limit_s: float | None = None
    t0: float = field(default_factory=time.perf_counter)
    c0: float = field(default_factory=time.process_time)

    @property
    def timed(self) -> bool:
        return self.wall_limit_s is not None or self.cpu_limit_s is not None

    def fraction(self, step: int) -> float:
        """0..1: steps done, wall or CPU time used, whichever bound is nearest."""
        parts = [step / max(self.steps, 1)]
        if self.wall_limit_s is not None:
            parts.append((time.perf_counter() - self.t0) / max(self.wall_limit_s, 1e-9))
        if self.cpu_limit_s is not None:
            parts.append((time.process_time() - self.c0) / max(self.cpu_limit_s, 1e-9))
        return min(1.0, max(parts))

    def over(self) -> bool:
        """Past a time limit?"""
        late = self.wall_limit_s is not None and time.perf_counter() - self.t0 > self.wall_limit_s
        return late or (self.cpu_limit_s is not None and time.process_time() - self.c0 > self.cpu_limit_s)


class LoopBar:
    """A tqdm bar over a loop's budget: its steps, or per cent of its time when timed
    (the step count then shows beside it)."""

    def __init__(self, budget: Budget, *, desc: str, initial: int = 0, disable: bool = False) -> None:
        self.budget, self.step = budget, initial
        if budget.timed:
            self.bar = progress_bar(
                total=100,
                desc=desc,
                unit="%",
                disable=disable,
                bar_format="{l_bar}{bar}| {n:.0f}/100 % of the time budget [{elapsed}<{remaining}{postfix}]",
            )
        else:
            self.bar = progress_bar(total=budget.steps, initial=initial, desc=desc, unit="step", disable=disable)

    def update(self, steps: int = 1) -> None:
        self.step += steps
        if self.budget.timed:
            done = round(100 * self.budget.fraction(self.step), 1)
            if done > self.bar.n:
                self.bar.update(done - self.bar.n)
        else:
            self.bar.update(steps)

    def set_postfix(self, **values: Any) -> None:
        if self.budget.timed:
            values = {"step": self.step, **values}
        self.bar.set_postfix(**values)

    def close(self) -> None:
        self.bar.close()
