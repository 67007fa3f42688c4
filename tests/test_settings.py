"""Each setting is defined once: its field gives the flag, the environment variable, the default
and the help; a flag wins over the variable, the variable over the default. Every command's
help works as installed."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from service.cli.graspd import build_parser
from service.cli.options import OptionError, settings_from_flags
from service.serve.settings import ServerSettings
from training.cli.graspd_train import TrainSettings
from training.cli.graspd_train import build_parser as train_parser
from training.gcn.train_config import TrainConfig

BIN = Path(sys.executable).parent


def test_serve_flags_are_the_settings_fields(monkeypatch):
    monkeypatch.setenv("GRASPD_WORKERS", "3")
    monkeypatch.setenv("GRASPD_HTTP_PORT", "9000")
    monkeypatch.setenv("GRASPD_WARMUP", "false")
    args = build_parser().parse_args(["serve", "--http-port", "9100", "--queue", "4"])
    settings = settings_from_flags(ServerSettings, args)
    assert (settings.http_port, settings.queue, settings.workers) == (9100, 4, 3)
    assert settings.warmup is False and settings.grpc_port == 50051  # env; default
    args = build_parser().parse_args(["serve", "--warmup"])
    assert settings_from_flags(ServerSettings, args).warmup is True


def test_a_bad_flag_or_variable_is_named(monkeypatch):
    monkeypatch.setenv("GRASPD_QUEUE", "lots")
    args = build_parser().parse_args(["serve", "--workers", "0"])
    with pytest.raises(OptionError) as refused:
        settings_from_flags(ServerSettings, args)
    assert "--workers '0': Input should be greater than or equal to 1" in str(refused.value)
    assert "GRASPD_QUEUE='lots': Input should be a valid integer" in str(refused.value)


def test_train_flags_are_the_train_config_fields(monkeypatch):
    monkeypatch.setenv("GRASPD_TRAIN_STEPS", "7")
    args = train_parser().parse_args(
        ["gripper", "--data", "d", "--out", "o", "--head", "multi-angle", "--lr", "0.01"]
    )
    config = TrainConfig.model_validate(settings_from_flags(TrainSettings, args).model_dump())
    assert (config.effector, config.head, config.lr, config.steps) == (
        "gripper",
        "multi-angle",
        0.01,
        7,
    )
    assert config.points == TrainConfig.model_fields["points"].default
    args = train_parser().parse_args(
        ["suction", "--data", "d", "--out", "o", "--head", "multi-angle"]
    )
    with pytest.raises(OptionError, match="gripper head"):
        settings_from_flags(TrainSettings, args)


@pytest.mark.parametrize(
    ("command", "words"),
    [
        (["graspd", "serve", "--help"], ["GRASPD_HTTP_PORT", "--grpc-tls-cert", "--no-warmup"]),
        (["graspd", "preprocess", "--help"], ["GRASPD_MIN_CONFIDENCE", "--rim-width"]),
        (["graspd", "detect", "--help"], ["GRASPD_URL", "--top-k"]),
        (["graspd-train", "--help"], ["GRASPD_TRAIN_STEPS", "--decay-every", "--checkpoint-every"]),
        (["graspd-train-fcn", "--help"], ["GRASPD_TRAIN_FCN_BUDGET_MINUTES", "--threads"]),
        (["graspd-eval", "--help"], ["precision", "benchmark"]),
        (["graspd-eval", "benchmark", "--help"], ["--fcn-steps", "gcn-vs-fcn.md"]),
        (["graspd-eval", "precision", "--help"], ["--method", "--splits"]),
        (["graspd-export", "--help"], ["--report", "preprocessing"]),
        (["graspd-data", "--help"], ["generate", "heightmap"]),
    ],
)  # fmt: skip
def test_every_command_explains_itself(command, words):
    run = subprocess.run(
        [BIN / command[0], *command[1:]], capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 0, run.stderr
    text = " ".join(run.stdout.split())
    for word in words:
        assert word in text, (command, word)
