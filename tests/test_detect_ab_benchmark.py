"""benchmarks/detect_ab.py, short: this tree against itself, one round of one call on the
sample: it prints the row, and the same code gives the same answer in two processes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_the_detection_ab_benchmark_finds_the_same_answer_for_the_same_code():
    out = subprocess.run(
        [sys.executable, "benchmarks/detect_ab.py", str(ROOT), "--rounds", "1", "--calls", "1",
         "--scenes", "sample"],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    rows = [line.split(" | ") for line in out.stdout.splitlines() if line.startswith("| bin-")]
    assert len(rows) == 1
    before, after, ratio, same = rows[0][1:5]
    assert float(before) > 0 and float(after) > 0 and float(ratio) > 0
    assert same.strip(" |") == "yes"
    assert "- bin-scene, before: decode" in out.stdout
