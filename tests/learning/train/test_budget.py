"""A loop bounded by time follows the time: its bar, and the IDM's learning-rate
schedule (a budgeted run is given a million steps and a limit)."""

from __future__ import annotations

import time

import pytest

from legnav.learning.train.budget import Budget, LoopBar
from legnav.learning.models.idm import cosine_lr_at


def test_fraction_follows_the_nearest_bound() -> None:
    assert Budget(100).fraction(25) == pytest.approx(0.25)
    assert not Budget(100).timed
    timed = Budget(1_000_000, wall_limit_s=0.2)
    assert timed.timed and timed.fraction(10) < 0.5 and not timed.over()
    time.sleep(0.25)
    assert timed.fraction(10) == 1.0 and timed.over()
    busy = Budget(1_000_000, cpu_limit_s=0.05)
    t = time.process_time()
    while time.process_time() - t < 0.03:  # bounded: 30 ms of CPU
        pass
    assert 0.4 < busy.fraction(0) < 1.0


def test_bar_counts_time_when_timed(capsys) -> None:
    bar = LoopBar(Budget(1_000_000, wall_limit_s=0.1), desc="t")
    for _ in range(3):
        bar.update()
    time.sleep(0.12)
    bar.update()
    bar.set_postfix(loss=1.0)
    assert bar.bar.n == 100 and bar.step == 4
    bar.close()
    steps = LoopBar(Budget(10), desc="s")
    steps.update(3)
    assert steps.bar.n == 3 and steps.bar.total == 10
    steps.close()


def test_cosine_schedule_runs_from_base_to_its_final_fraction() -> None:
    assert cosine_lr_at(1.0, 0.0, 0.1) == pytest.approx(1.0)
    assert cosine_lr_at(1.0, 0.5, 0.1) == pytest.approx(0.55)  # halfway down the cosine
    assert cosine_lr_at(1.0, 1.0, 0.1) == pytest.approx(0.1)
    assert cosine_lr_at(1.0, -1.0, 0.1) == pytest.approx(1.0)  # clamped before the start
    assert cosine_lr_at(1.0, 2.0, 0.1) == pytest.approx(0.1)  # clamped past the end
