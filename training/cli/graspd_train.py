"""`graspd-train`: train a DeepGCN affordance network on a graspd-data dataset."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pydantic import ValidationError

from service.core.errors import describe_validation_error
from training.cli.workers import add_workers_option


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspd-train",
        description="Train the suction or gripper network on the train split of a graspd-data "
        "folder (scenes preprocessed by the service's pipeline once, cached under DATA/cache). "
        "Adam (lr 1e-3, beta1 0.9), step decay x0.5, a fresh point sample every step, neutral "
        "at zero loss, random rotation about z for suction only. Writes OUT/checkpoint.pt, "
        "OUT/metrics.csv (loss per step) and OUT/config.json; run again with the same "
        "settings to resume.",
    )
    parser.add_argument("effector", choices=["suction", "gripper"])
    parser.add_argument("--data", type=Path, required=True, help="dataset folder")
    parser.add_argument("--out", type=Path, required=True, help="run folder")
    parser.add_argument(
        "--variant",
        choices=["paper", "fast"],
        default="fast",
        help="graph: paper = dynamic feature-space k-NN, fast = one xyz graph",
    )
    parser.add_argument(
        "--head",
        choices=["per-rotation", "multi-angle"],
        default="per-rotation",
        help="gripper: per-rotation = the paper's pass per rotated cloud (default); "
        "multi-angle = one pass predicting all 16 angles",
    )
    parser.add_argument("--steps", type=int, default=1000, help="total steps (default 1000)")
    parser.add_argument("--batch", type=int, help="clouds per step (default 2 suction, 6 gripper)")
    parser.add_argument("--points", type=int, default=8192, help="points per cloud (8192)")
    parser.add_argument(
        "--decay-every",
        type=int,
        help="halve the learning rate every N steps (20000 suction, 50000 gripper)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    parser.add_argument("--checkpoint-every", type=int, default=100, help="steps (default 100)")
    add_workers_option(parser, "preprocessing")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from training.gcn.train_gcn import TrainConfig, train

    try:
        config = TrainConfig(
            effector=args.effector,
            variant=args.variant,
            head=args.head,
            steps=args.steps,
            batch=args.batch,
            points=args.points,
            decay_every=args.decay_every,
            seed=args.seed,
            checkpoint_every=args.checkpoint_every,
        )
        last = train(args.data, args.out, config, args.workers)
    except ValidationError as exc:
        print(f"graspd-train: {describe_validation_error(exc)}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"graspd-train: {exc}", file=sys.stderr)
        return 2
    print(
        f"step {last['step']}: loss {last['loss']}, {last['seconds']} s of training; "
        f"{args.out / 'checkpoint.pt'}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
