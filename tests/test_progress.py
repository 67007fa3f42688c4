"""The long jobs' progress bar: the time left follows whichever ends a job first, its count
or its time budget."""

from __future__ import annotations

import io

import pytest

from training import progress as progress_module
from training.progress import Progress


@pytest.fixture
def clock(monkeypatch):
    """A perf_counter that moves only when the test says so (seconds)."""
    now = [1000.0]
    monkeypatch.setattr(progress_module.time, "perf_counter", lambda: now[0])
    return now


def _last_line(stream: io.StringIO) -> str:
    return stream.getvalue().split("\r")[-1].strip()


def test_the_time_left_is_the_counts_when_no_budget_binds(clock):
    stream = io.StringIO()
    bar = Progress(100, "steps", stream=stream, budget_s=3600.0)
    clock[0] += 10.0
    bar.step(10)
    bar.close()
    line = _last_line(stream)
    assert line.startswith("[###---") and "10/100 steps" in line, line
    assert "1.00 s each" in line and "1:30 left" in line and "budget" not in line, line


def test_a_budget_that_ends_the_job_first_sets_the_bar_and_the_time_left(clock):
    """A resumed run: 200 s of a 600 s budget spent before, 100 s now; 60 000 steps at 1 s
    each would take far longer, so 300 s of the budget are what is left."""
    stream = io.StringIO()
    bar = Progress(60_000, "steps", done=500, stream=stream, budget_s=600.0, spent_s=200.0)
    clock[0] += 100.0
    bar.step(100)
    bar.close()
    line = _last_line(stream)
    assert line.startswith("[" + "#" * 15 + "-" * 15 + "]"), line
    assert "600/60000 steps" in line and "5:00 of the budget left" in line, line
