"""How many processes the long jobs use: --workers, else GRASPD_WORKERS, else every core."""

from __future__ import annotations

import argparse
import os


def available_cores() -> int:
    """Cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def add_workers_option(parser: argparse.ArgumentParser, what: str) -> None:
    """A --workers option for `what`, defaulting to GRASPD_WORKERS or all cores."""
    default = int(os.environ.get("GRASPD_WORKERS", "0")) or available_cores()
    parser.add_argument(
        "--workers",
        type=int,
        default=default,
        help=f"processes for {what} (default: GRASPD_WORKERS, else all cores: {default})",
    )
