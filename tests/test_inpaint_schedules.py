"""The samplers' schedules as pure functions: RePaint's jump schedule and the level lists."""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import pytest

from relightify.inpaint import _steps
from relightify.inpaint.repaint import jump_schedule
from relightify.schedule import linear_schedule


@pytest.mark.parametrize(
    "n, jump_length, jump_n_sample",
    [(250, 10, 10), (1000, 10, 10), (24, 5, 3), (7, 3, 2), (5, 10, 10), (10, 1, 4), (30, 10, 1)],
)
def test_jump_schedule_invariants(n: int, jump_length: int, jump_n_sample: int) -> None:
    path = np.array(jump_schedule(n, jump_length, jump_n_sample))
    assert path[0] == n - 1 and path[-1] == -1
    assert set(np.abs(np.diff(path))) == {1} or n == 1
    assert path.min() == -1 and path.max() == n - 1
    # Every level is denoised once on the way down plus jump_length more times at each
    # resampling point below the top block (points every jump_length levels from clean).
    points = len(range(0, n - jump_length, jump_length))
    down = int((np.diff(path) < 0).sum())
    assert down == n + points * (jump_n_sample - 1) * jump_length
    # The chain reaches clean once per resampling of the last point, and never re-noises
    # past the level it jumped from.
    assert (path == -1).sum() == (jump_n_sample if n > jump_length else 1)


def test_jump_schedule_of_the_repaint_defaults() -> None:
    path = jump_schedule(250, 10, 10)
    assert int((np.diff(path) < 0).sum()) == 2410  # 9.64 plain runs
    assert path[:12] == list(range(249, 237, -1))


def test_jump_schedule_without_resampling_is_a_plain_descent() -> None:
    assert jump_schedule(6, 2, 1) == [5, 4, 3, 2, 1, 0, -1]


def test_jump_schedule_small_case_by_hand() -> None:
    # 5 levels, points at 0 and 2 levels above clean, each resampled twice.
    assert jump_schedule(5, 2, 3) == [
        4, 3, 2, 1, 2, 3, 2, 1, 2, 3, 2, 1, 0, -1, 0, 1, 0, -1, 0, 1, 0, -1,
    ]  # fmt: skip


def test_jump_schedule_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match=">= 1"):
        jump_schedule(10, 0, 10)


def test_levels() -> None:
    s = linear_schedule(1000)
    full = _steps.levels(s, None)
    assert full == list(range(999, -2, -1))
    strided = _steps.levels(s, 200)
    assert strided[0] == 996 and strided[-2:] == [1, -1] and len(strided) == 201
    assert all(a > b for a, b in pairwise(strided))
    assert _steps.levels(s, 1000) == full
    with pytest.raises(ValueError):
        _steps.levels(s, 1001)
