"""benchmarks/gil_stalls.py, small: one detection per scene, a row per scene with the ticking
thread's longest wait."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_stall_benchmark_prints_each_scenes_longest_wait():
    out = subprocess.run(
        [sys.executable, "benchmarks/gil_stalls.py", "--calls", "1", "--", "gripper_scorer=hybrid"],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    assert "scorers: suction auto, gripper hybrid" in out.stdout
    rows = [line for line in out.stdout.splitlines() if line.startswith("- ")]
    assert rows and rows[0].startswith("- bin-scene, 1 detection of ")
    assert all("longest wait" in row and "over 50 ms" in row for row in rows)
