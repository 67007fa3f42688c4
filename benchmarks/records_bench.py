"""What the pick records cost: the time a request's handler spends queueing its record, the
writer's time to build and write one (with and without its images), the database's bytes per
request, feedback reports per second from eight threads at once, and a statistics query, on
a fresh SQLite file in a temporary folder; then the statistics' queries again over 30 days of
a busy cell's hourly rows. Records are of one real detection of the bundled sample (its trace and
answer), written under different request ids.

    python benchmarks/records_bench.py --records 200 --history-days 30
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from sqlalchemy import insert

from service.api.schemas import DetectOptions, FeedbackRequest
from service.client import load_request
from service.core.cell import Recording
from service.core.scene import sample_scene_dir
from service.core.version import cpu_model
from service.grasping.detector import Detector
from service.records import tables
from service.records.stats import latency_bucket
from service.serve.pick_records import Answered, Recorder
from service.serve.settings import ServerSettings

FEEDBACK_THREADS = 8
HISTORY_CELL = "busy-cell"
PICK_CYCLE_S = 3.5
"""A busy cell's pick cycle: one request and one report that often."""


def _ms(samples: list[float]) -> str:
    p95 = sorted(samples)[int(0.95 * len(samples))]
    return f"median {statistics.median(samples) * 1e3:.3f} ms, p95 {p95 * 1e3:.3f} ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--records", type=int, default=200, help="records written per case")
    parser.add_argument(
        "--history-days",
        type=float,
        default=30,
        help="days of one busy cell's statistics rows added before timing the queries again",
    )
    args = parser.parse_args()
    print(f"machine: {cpu_model()}")
    detector = Detector(Path("models"), {"suction": "auto", "gripper": "baseline"})
    request = load_request(sample_scene_dir(), DetectOptions(), "bench")
    response, trace = detector.detect_traced(request)
    size_mb = sum(len(b) for b in request.images.values()) / 1e6
    print(f"one detection of the bundled sample: {len(response.grasps)} grasps, "
          f"{len(trace.points_bin)} points; its image files {size_mb:.2f} MB")  # fmt: skip
    for images in (False, True):
        with tempfile.TemporaryDirectory() as folder:
            settings = ServerSettings(data_dir=Path(folder), record_images=images)
            recorder = Recorder(settings)
            policy = Recording(images=images)
            policy = Recording(images=images)
            store = recorder.store()
            queue_s, build_s, write_s = [], [], []
            ids = []
            for i in range(args.records):
                answer = response.model_copy(update={"request_id": f"r{i}"})
                t = time.perf_counter()
                recorder.record("http", request, None, answer, trace, 1000.0)
                queue_s.append(time.perf_counter() - t)
                ids.append(answer.request_id)
            recorder.wait_written(600)
            sent = request if images else request.model_copy(update={"images": {}})
            size = sum(len(b) for b in request.images.values())
            for i in range(min(args.records, 50)):  # the writer's work, apart from the queue
                answer = response.model_copy(update={"request_id": f"w{i}"})
                answered = Answered(
                    "http", sent, None, answer, trace, 1000.0, time.time(), policy, size
                )
                t = time.perf_counter()
                record = answered.record()
                build_s.append(time.perf_counter() - t)
                t = time.perf_counter()
                store.add_request(record)
                write_s.append(time.perf_counter() - t)
            summary_kb = len(record.summary.model_dump_json()) / 1e3
            cloud_kb = len(record.cloud) / 1e3
            total = store.count("requests")
            on_disk = sum(f.stat().st_size for f in Path(folder).iterdir())
            print(f"\nimages kept: {images}; {total} records in {on_disk / 1e6:.1f} MB "
                  f"({on_disk / total / 1e3:.1f} kB a request, WAL included)")  # fmt: skip
            print(f"  one record: summary {summary_kb:.1f} kB, scored points {cloud_kb:.1f} kB, "
                  f"images {sum(len(b) for b in record.images.values()) / 1e3:.0f} kB")  # fmt: skip
            print(f"  queueing in the request's handler: {_ms(queue_s)}")
            print(f"  building one record (writer thread): {_ms(build_s)}")
            print(f"  writing it (one transaction): {_ms(write_s)}")
            if not images:
                ranks = range(1, len(response.grasps) + 1)
                reports = [
                    FeedbackRequest(request_id=rid, rank=rank, outcome="picked")
                    for rid in ids
                    for rank in ranks
                ]
                t = time.perf_counter()
                with ThreadPoolExecutor(FEEDBACK_THREADS) as pool:
                    list(pool.map(recorder.feedback, reports))
                seconds = time.perf_counter() - t
                print(f"  feedback: {len(reports)} reports from {FEEDBACK_THREADS} threads in "
                      f"{seconds:.2f} s = {len(reports) / seconds:.0f} reports/s; stored "
                      f"{store.count('feedback')}")  # fmt: skip
                _time_statistics(store)
                _add_history(store, args.history_days)
                _time_statistics(store)
            recorder.close()


def _time_statistics(store) -> None:
    """The statistics and a cell's success per hour, as the console asks for them."""
    stats_s, hours_s = [], []
    for _ in range(5):
        t = time.perf_counter()
        rows = store.stats(0).rows
        stats_s.append(time.perf_counter() - t)
        t = time.perf_counter()
        store.attempts_by_hour(HISTORY_CELL, 0)
        hours_s.append(time.perf_counter() - t)
    requests = sum(r.requests for r in rows) // 2
    print(f"  statistics of {requests} requests and {sum(r.reports for r in rows)} reports "
          f"({store.count('hourly_stats')} hourly rows, {store.count('hourly_latency')} latency "
          f"rows): {_ms(stats_s)}; a cell's success per hour: {_ms(hours_s)}")  # fmt: skip


def _add_history(store, days: float) -> None:
    """`days` of one cell answering every PICK_CYCLE_S (both end effectors, one report an
    answer), counted per hour as the writer counts them, written straight into the hourly
    tables (writing each answer through the store would take hours here)."""
    n = int(days * 86_400 / PICK_CYCLE_S)
    rng = np.random.default_rng(0)
    at = time.time() - rng.uniform(0, days * 86_400, n)
    hour = (at // 3600).astype(int)
    bucket = np.array([latency_bucket(ms) for ms in rng.normal(900, 120, n).clip(300)])
    outcome = rng.choice(["picked", "dropped", "missed"], n, p=[0.9, 0.05, 0.05])
    key = {"cell": HISTORY_CELL, "scorer": "baseline", "model": "", "version": ""}
    stats, latency = [], []
    for h in np.unique(hour):
        mine = hour == h
        counts = {o: int((outcome[mine] == o).sum()) for o in tables.OUTCOME_COLUMNS}
        for effector in ("suction", "gripper"):
            reports = counts if effector == "gripper" else dict.fromkeys(counts, 0)
            stats.append(key | {"hour": int(h), "end_effector": effector,
                                "requests": int(mine.sum()), **reports})  # fmt: skip
            for b, k in zip(*np.unique(bucket[mine], return_counts=True), strict=True):
                latency.append(key | {"hour": int(h), "end_effector": effector,
                                      "bucket": int(b), "requests": int(k)})  # fmt: skip
    with store.engine.begin() as db:
        db.execute(insert(tables.hourly_stats), stats)
        db.execute(insert(tables.hourly_latency), latency)
    print(f"  + {days:g} days of one cell's hourly statistics ({n} answers, one every "
          f"{PICK_CYCLE_S:g} s, each with a report):")  # fmt: skip


if __name__ == "__main__":
    main()
