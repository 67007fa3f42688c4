"""`graspd-train`: train a DeepGCN affordance network on a graspd-data dataset. Its settings are
TrainConfig's fields (training.gcn.train_config): each is a flag and a GRASPD_TRAIN_* variable."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pydantic_settings import BaseSettings, SettingsConfigDict

from service.cli.options import OptionError, add_settings_flags, settings_from_flags
from service.core.errors import EXIT_REFUSED, GraspdError
from training.cli.workers import add_workers_option
from training.gcn.train_config import TrainConfig


class TrainSettings(BaseSettings, TrainConfig):
    """TrainConfig from flags, then GRASPD_TRAIN_* variables, then its defaults."""

    model_config = SettingsConfigDict(env_prefix="GRASPD_TRAIN_", extra="forbid")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspd-train",
        description="Train the suction or gripper network on the train split of a graspd-data "
        "folder (scenes preprocessed by the service's pipeline once, cached under DATA/cache). "
        "Adam, step decay, a fresh point sample every step, neutral at zero loss, random "
        "rotation about z for suction only, as the paper. Writes OUT/checkpoint.pt, "
        "OUT/metrics.csv (loss per step) and OUT/config.json; with --validate-every, "
        "OUT/validation.csv and the best weights OUT/best.pt; stops at --steps or "
        "--budget-minutes; run again with the same settings to resume. Every option can also "
        "be set by the environment variable named in its help; a flag wins over the variable.",
    )
    parser.add_argument("effector", choices=["suction", "gripper"], help="the network to train")
    parser.add_argument("--data", type=Path, required=True, help="dataset folder")
    parser.add_argument("--out", type=Path, required=True, help="run folder")
    add_settings_flags(parser, TrainSettings, skip=("effector",))
    add_workers_option(parser, "preprocessing")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from training.gcn.train_gcn import train

    try:
        settings = settings_from_flags(TrainSettings, args)
        config = TrainConfig.model_validate(settings.model_dump())
        last = train(args.data, args.out, config, args.workers)
    except (OptionError, ValueError, GraspdError) as exc:
        print(f"graspd-train: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    print(
        f"step {last['step']}: loss {last['loss']}, {last['seconds']} s of training; "
        f"{args.out / 'checkpoint.pt'}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
