"""`graspd-train-fcn`: train the paper's two-stream FCN baseline on a graspd-data dataset, so
that `graspd-eval benchmark --fcn PARENT` compares it with the GCNs. Its settings are
FcnConfig's fields (training.fcn.train_fcn): each is a flag and a GRASPD_TRAIN_FCN_* variable."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pydantic_settings import BaseSettings, SettingsConfigDict

from service.cli.options import OptionError, add_settings_flags, settings_from_flags
from service.core.errors import EXIT_REFUSED, GraspdError
from training.fcn.train_fcn import CHECKPOINT, FcnConfig


class FcnSettings(BaseSettings, FcnConfig):
    """FcnConfig from flags, then GRASPD_TRAIN_FCN_* variables, then its defaults."""

    model_config = SettingsConfigDict(env_prefix="GRASPD_TRAIN_FCN_", extra="forbid")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspd-train-fcn",
        description="Train the FCN baseline for the suction cup or the gripper on the train "
        "split of a graspd-data folder, as the paper (SGD, constant learning rate, neutral "
        "pixels at zero loss). Writes OUT/fcn.pt and OUT/summary.json at the end, and "
        f"OUT/{CHECKPOINT} as it goes; stops at --steps or --budget-minutes (training time "
        "summed over resumes); run again with the same settings to resume, or with more "
        "minutes to go on. For `graspd-eval benchmark --fcn PARENT`, OUT is "
        "PARENT/EFFECTOR-rDEPTH. Every option can also be set by the environment variable "
        "named in its help; a flag wins over the variable.",
    )
    parser.add_argument("effector", choices=["suction", "gripper"], help="the FCN to train")
    parser.add_argument("--data", type=Path, required=True, help="dataset folder")
    parser.add_argument("--out", type=Path, required=True, help="run folder")
    add_settings_flags(parser, FcnSettings, skip=("effector",))
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from training.data.dataset import folders_by_split
    from training.fcn.train_fcn import train_fcn

    try:
        settings = settings_from_flags(FcnSettings, args)
        config = FcnConfig.model_validate(settings.model_dump())
        folders = folders_by_split(args.data).get("train")
        if not folders:
            raise ValueError(f"{args.data}: no train scenes")
        summary = train_fcn(config, folders, args.out)
    except (OptionError, ValueError, GraspdError) as exc:
        print(f"graspd-train-fcn: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    print(
        f"step {summary['steps']} ({summary['stopped']}): {summary['wall_time_s'] / 60:.1f} min "
        f"of training; {args.out / 'fcn.pt'}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
