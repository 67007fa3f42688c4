"""What the compose file and the Dockerfile must say, checked without a container runtime: the
GPU box's reservation, the CPU profile without it, the README's own install. That they build
and run is tests/test_container.py (podman)."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent


def _readme_main_command() -> str:
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```bash\n(.*?)\n```", readme, re.S)
    return next(b for b in blocks if "graspd serve" in b and "apt-get" in b)


def test_compose_file_names_what_a_gpu_box_needs():
    compose = yaml.safe_load((ROOT / "deploy" / "docker-compose.yml").read_text())
    service = compose["services"]["graspd"]
    assert service["profiles"] == ["gpu"]
    assert service["build"]["args"]["VARIANT"] == "gpu"
    assert service["build"]["context"] == ".."
    assert {"8080:8080", "50051:50051"} <= set(service["ports"])
    device = service["deploy"]["resources"]["reservations"]["devices"][0]
    assert device["driver"] == "nvidia" and "gpu" in device["capabilities"]
    assert "/readyz" in " ".join(service["healthcheck"]["test"])
    assert service["restart"] in ("always", "unless-stopped")
    mounts = {v.split(":")[1]: v.split(":")[0] for v in service["volumes"]}
    assert service["environment"]["GRASPD_MODELS"] in mounts
    assert (ROOT / "deploy" / mounts["/models"]).resolve() == ROOT / "models"
    assert service["environment"]["GRASPD_DEVICE"] == "cuda"
    assert service["environment"]["GRASPD_API_KEY"].startswith("${GRASPD_API_KEY:?"), (
        "compose must refuse to start without a key rather than serve without one"
    )


def test_compose_cpu_profile_is_the_gpu_service_without_the_gpu():
    compose = yaml.safe_load((ROOT / "deploy" / "docker-compose.yml").read_text())
    gpu, cpu = compose["services"]["graspd"], compose["services"]["graspd-cpu"]
    assert cpu["profiles"] == ["cpu"] and cpu["build"]["args"]["VARIANT"] == "cpu"
    assert "deploy" not in cpu and cpu["environment"]["GRASPD_DEVICE"] == "cpu"
    shared = set(gpu) - {"profiles", "build", "image", "environment", "deploy"}
    assert shared and all(cpu[key] == gpu[key] for key in shared)
    assert {k: v for k, v in cpu["environment"].items() if k != "GRASPD_DEVICE"} == {
        k: v for k, v in gpu["environment"].items() if k != "GRASPD_DEVICE"
    }


def test_dockerfile_installs_like_the_readme_and_serves():
    docker = (ROOT / "Dockerfile").read_text()
    command = _readme_main_command()
    readme_apt = set(re.search(r"apt-get install -y ([^&]+)", command).group(1).split())
    docker_apt = set(re.search(r"apt-get install -y ([^&\\]+)", docker).group(1).split())
    assert readme_apt - {"python3-venv"} <= docker_apt - {"--no-install-recommends"}
    assert "pip install ." in command
    assert re.search(r'pip install (--no-cache-dir )?"?\.(\[postgres\])?"?\s', docker)
    assert "ARG VARIANT=cpu" in docker and "onnxruntime-gpu[cuda,cudnn]" in docker
    assert re.search(r"^ARG BASE=\S+\nFROM \$\{BASE\}$", docker, re.M)
    assert 'CMD ["serve"]' in docker and "EXPOSE 8080 50051" in docker
    assert "HEALTHCHECK" in docker and "/readyz" in docker
    assert "COPY models ./models" in docker and "torch" not in docker.split("\nFROM", 1)[1]
    for path in re.findall(r"^COPY (\S+)", docker, re.M):
        assert (ROOT / path).exists(), path
