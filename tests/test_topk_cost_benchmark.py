"""benchmarks/topk_cost.py, small: every k it is asked for prints a row, the heap and the
selection path each appear, and asking for more neighbours keeps the same first ones."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_topk_benchmark_finds_the_same_neighbours_on_both_paths():
    out = subprocess.run(
        [sys.executable, "benchmarks/topk_cost.py", "--points", "400", "--keep", "40",
         "--ks", "40", "77", "78", "90", "--runs", "2"],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    assert "selection from k = 78; the exporter asks for 78 to keep 40" in out.stdout
    assert "float32 matmul peak at the end" in out.stdout
    rows = [
        line.split(" | ") for line in out.stdout.splitlines() if line[:3] in ("| 4", "| 7", "| 9")
    ]
    assert [r[0].strip("| ") for r in rows] == [
        "40 (heap)",
        "77 (heap)",
        "78 (selection)",
        "90 (selection)",
    ]
    assert all(r[3].strip(" |") == "yes" for r in rows)
