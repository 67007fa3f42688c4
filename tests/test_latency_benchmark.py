"""benchmarks/latency.py, short: it starts a real server, commissions a cell, times every
interface and end effector, and prints the machine, the isolated networks and the tables."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_the_latency_benchmark_prints_every_row():
    out = subprocess.run(
        [sys.executable, "benchmarks/latency.py", "--requests", "2", "--scenes", "sample-cell",
         "--clients", "1", "--workers"],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    text = out.stdout
    assert re.search(r"float32 matmul peak \d+ GFLOP/s", text)
    assert re.search(r"\d+ GFLOP/s \(onnxruntime\)", text)  # the peak the networks run at
    assert re.search(r"- suction network \(suction\.onnx.*sample-cell \d+ ms", text)
    rows = [line.split(" | ") for line in text.splitlines() if line.startswith("| sample-cell |")]
    client_rows = [r for r in rows if len(r) == 8]
    assert {(r[1], r[2]) for r in client_rows} == {
        (e, i) for e in ("suction", "gripper", "both") for i in ("HTTP", "HTTP multipart", "gRPC")
    }
    for r in client_rows:
        assert re.fullmatch(r"\d+/\d+/\d+", r[4]), r
        ratio = r[7].rstrip(" |")
        assert float(ratio) > 1.0, r  # both default scorers run a network; a request costs more
    assert "| scene | end effectors | decode | points | localize |" in text
