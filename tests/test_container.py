"""The image built and run here with podman (deploy/smoke.sh): it builds, becomes ready, answers
the bundled sample over HTTP and gRPC with the grasps the same commit gives outside the
container, and exits 0 on SIGTERM. Skipped, with its reason, where podman or a base image is
missing."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LOCAL_BASE = "localhost/graspd-base:bookworm"
"""What deploy/base-image.sh makes where no registry of container images is reachable."""

pytestmark = pytest.mark.slow


def _base_image() -> str:
    if shutil.which("podman") is None:
        pytest.skip("podman is not installed (apt-get install podman runc)")
    base = os.environ.get("GRASPD_IMAGE_BASE")
    if base:
        return base
    if subprocess.run(["podman", "image", "exists", LOCAL_BASE]).returncode == 0:
        return LOCAL_BASE
    pytest.skip(
        f"no base image: run deploy/base-image.sh (makes {LOCAL_BASE}) or set GRASPD_IMAGE_BASE"
    )


def test_the_image_builds_serves_and_answers_as_outside_it():
    base = _base_image()
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    result = subprocess.run(
        [ROOT / "deploy" / "smoke.sh", "--base", base, "--tag", "localhost/graspd:test"],
        capture_output=True, text=True, timeout=1200, env=env,
    )  # fmt: skip
    print(result.stdout)
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.rstrip().endswith("smoke: ok")
    assert "same grasps, container HTTP vs host HTTP" in result.stdout
    assert "same grasps, container gRPC vs container HTTP" in result.stdout


def test_compose_brings_up_the_cpu_profile_healthy_and_takes_it_down():
    base = _base_image()
    here = Path(sys.executable).parent
    compose = shutil.which("podman-compose", path=f"{here}{os.pathsep}{os.environ['PATH']}")
    if compose is None:
        pytest.skip("podman-compose is not installed (pip install podman-compose)")
    path = os.pathsep.join([str(here), str(Path(compose).parent)])
    env = {**os.environ, "PATH": f"{path}{os.pathsep}{os.environ['PATH']}"}
    result = subprocess.run(
        [ROOT / "deploy" / "compose-smoke.sh", "--base", base],
        capture_output=True, text=True, timeout=1200, env=env,
    )  # fmt: skip
    print(result.stdout)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "health check: healthy" in result.stdout and "without the key: refused" in result.stdout
    assert result.stdout.rstrip().endswith("compose: ok")
