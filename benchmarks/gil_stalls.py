"""How long a detection keeps every other Python thread of the server waiting (Python's GIL,
held by C code that does not release it): the longest wait of a thread that asks to run every
millisecond, beside detections in-process and, with --overload, inside a real server under
benchmarks/load.py's overload row (8 clients, one worker, 20 % bad requests, a deadline many
requests reach), with Python's cyclic collections there (each holds the GIL). The event loop
that answers 504 at a deadline is such a thread: a stall of 150 ms makes an answer late
(load.py's bound is 100 ms after the deadline, the server answers 50 ms before it). Run, from
the repository root:

    python benchmarks/gil_stalls.py [--calls 4] [--overload] [-- serve flags as KEY=VALUE]
"""

from __future__ import annotations

import argparse
import gc
import os
import tempfile
import threading
import time
from pathlib import Path

import load  # benchmarks/load.py, beside this script

from service.client import load_request
from service.core.scene import sample_scene_dir
from service.core.version import cpu_model
from service.grasping.detector import Detector
from service.serve.servers import Servers
from service.serve.settings import ServerSettings

ROOT = Path(__file__).resolve().parent.parent
REALDATA = ROOT.parent / "shared" / "realdata"
TICK_S = 0.001
"""The ticking thread sleeps this long between ticks; a wait beyond it is a stall."""


class Ticker:
    """A thread that wakes every TICK_S while it runs and records how long each wake took."""

    def __init__(self) -> None:
        self.gaps_s: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        last = time.perf_counter()
        while not self._stop.is_set():
            time.sleep(TICK_S)
            now = time.perf_counter()
            self.gaps_s.append(now - last)
            last = now

    def __enter__(self) -> Ticker:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def summary(self) -> str:
        gaps = sorted(self.gaps_s) or [0.0]
        over = lambda s: sum(g > s for g in gaps)  # noqa: E731
        return (
            f"longest wait {gaps[-1] * 1000:.0f} ms, p99 "
            f"{gaps[int(0.99 * (len(gaps) - 1))] * 1000:.0f} ms; waits over 20 ms: {over(0.02)}, "
            f"over 50 ms: {over(0.05)}"
        )


class Collections:
    """Python's cyclic collections while it is entered: how long each took (the GIL held)."""

    def __init__(self) -> None:
        self.pauses_s: list[tuple[float, int]] = []
        self._began = 0.0

    def _record(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._began = time.perf_counter()
        else:
            self.pauses_s.append((time.perf_counter() - self._began, info["generation"]))

    def __enter__(self) -> Collections:
        gc.callbacks.append(self._record)
        return self

    def __exit__(self, *exc) -> None:
        gc.callbacks.remove(self._record)

    def summary(self) -> str:
        full = [p for p, generation in self.pauses_s if generation == 2]
        longest = max((p for p, _ in self.pauses_s), default=0.0)
        return (
            f"{len(self.pauses_s)} collections, the longest {longest * 1000:.0f} ms; "
            f"{len(full)} full, {max(full, default=0.0) * 1000:.0f} ms at most"
        )


def in_process(settings: ServerSettings, calls: int) -> None:
    """Each scene's detection `calls` times (after a warm-up) with the ticker beside it."""
    detector = Detector(
        settings.models, {"suction": settings.suction_scorer, "gripper": settings.gripper_scorer}
    )
    scenes = [sample_scene_dir()] + [
        REALDATA / name for name in ("arc-suction", "arc-twocam") if (REALDATA / name).is_dir()
    ]
    for folder in scenes:
        request = load_request(folder)
        detector.detect(request)
        with Ticker() as ticker:
            start = time.perf_counter()
            for _ in range(calls):
                detector.detect(request)
            each_ms = (time.perf_counter() - start) / calls * 1000
        detections = f"{calls} detection{'s' if calls > 1 else ''}"
        print(f"- {folder.name}, {detections} of {each_ms:.0f} ms: {ticker.summary()}")


def overload(settings: ServerSettings, seconds: float, deadline_s: float) -> None:
    """load.py's overload row against a server in this process, the ticker in it too."""
    for interface in ("http", "grpc"):
        servers = Servers(
            settings.model_copy(
                update={"host": "127.0.0.1", "http_port": 0, "grpc_port": 0, "workers": 1,
                        "queue": 2, "data_dir": Path(tempfile.mkdtemp(prefix="graspd-gil-"))}
            )
        )  # fmt: skip
        servers.start()
        tracked, frozen = len(gc.get_objects()), gc.get_freeze_count()
        start = time.perf_counter()
        gc.collect()
        print(
            f"- {interface} server started: a full collection took "
            f"{(time.perf_counter() - start) * 1000:.0f} ms ({tracked} objects tracked, "
            f"{frozen} frozen)"
        )
        try:
            with Ticker() as ticker, Collections() as collections:
                row = load.run_level(
                    f"http://127.0.0.1:{servers.http_port}",
                    f"127.0.0.1:{servers.grpc_port}",
                    interface,
                    clients=8,
                    seconds=seconds,
                    bad_share=0.2,
                    deadline_s=deadline_s,
                    processes=2,
                    pause_when_busy_s=load.RETRY_AFTER_S,
                ).summary()
        finally:
            servers.stop()
        print(
            f"- {interface}, 8 clients, {seconds:g} s, deadline {deadline_s:g} s: "
            f"{row['requests']} answers, {row['deadline_share']:.0%} at the deadline, "
            f"latest {row['worst_after_deadline_ms']:.0f} ms after it, late {row['late']}; "
            f"server process: {ticker.summary()}; {collections.summary()}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=4, help="detections per scene (default 4)")
    parser.add_argument("--overload", action="store_true", help="also load.py's overload row")
    parser.add_argument("--seconds", type=float, default=8.0, help="overload run length")
    parser.add_argument("--deadline-s", type=float, default=1.2, help="overload deadline")
    parser.add_argument("serve", nargs="*", help="server settings as KEY=VALUE (after --)")
    args = parser.parse_args()
    settings = ServerSettings(**dict(flag.split("=", 1) for flag in args.serve))
    print(
        f"# {cpu_model()}, {os.cpu_count()} cores; scorers: suction {settings.suction_scorer}, "
        f"gripper {settings.gripper_scorer}; a thread waking every {TICK_S * 1000:g} ms"
    )
    in_process(settings, args.calls)
    if args.overload:
        overload(settings, args.seconds, args.deadline_s)


if __name__ == "__main__":
    main()
