"""deploy/kubernetes: every object of the base and of each overlay is valid against the
Kubernetes schemas (kubernetes-validate, offline), and says what the service needs: probes on
its health routes, its ports and settings, the memory it was measured to use, the GPU overlay's
device, selectors that find the pods."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import jsonpatch
import kubernetes_validate
import pytest
import yaml

from service.serve.metrics import Metrics
from service.serve.settings import ServerSettings

ROOT = Path(__file__).resolve().parent.parent
KUBERNETES = ROOT / "deploy" / "kubernetes"
FOLDERS = ["base", "overlays/gpu", "overlays/in-flight-hpa"]
KUBERNETES_VERSION = "1.32.0"
"""The schemas validated against: a Kubernetes release still maintained when this was written."""
MEASURED_IDLE_MIB = 535
"""Resident memory of a fresh server with both networks loaded (README, Service figures)."""


def render(folder: Path) -> list[dict]:
    """What `kubectl kustomize folder` makes of these kustomizations, which use two features:
    resources (files, or folders with their own kustomization) in order, then JSON 6902
    patches on one target each."""
    kustomization = yaml.safe_load((folder / "kustomization.yaml").read_text())
    assert set(kustomization) <= {"apiVersion", "kind", "resources", "patches"}, (
        f"{folder}: a kustomize feature this renderer does not apply"
    )
    objects: list[dict] = []
    for resource in kustomization["resources"]:
        path = folder / resource
        if path.is_dir():
            objects += render(path)
        else:
            objects += [d for d in yaml.safe_load_all(path.read_text()) if d]
    for patch in kustomization.get("patches", []):
        target = patch["target"]
        [index] = [
            i
            for i, o in enumerate(objects)
            if o["kind"] == target["kind"] and o["metadata"]["name"] == target["name"]
        ]
        operations = yaml.safe_load((folder / patch["path"]).read_text())
        objects[index] = jsonpatch.apply_patch(objects[index], operations)
    return objects


def _one(objects: list[dict], kind: str, name: str = "graspd") -> dict:
    [found] = [o for o in objects if o["kind"] == kind and o["metadata"]["name"] == name]
    return found


@pytest.mark.parametrize("folder", FOLDERS)
def test_every_object_is_valid_kubernetes(folder):
    objects = render(KUBERNETES / folder)
    assert {o["kind"] for o in objects} == {
        "Deployment",
        "Service",
        "ConfigMap",
        "HorizontalPodAutoscaler",
        "PodDisruptionBudget",
    }
    for obj in objects:
        kubernetes_validate.validate(obj, KUBERNETES_VERSION, strict=True)


@pytest.mark.parametrize("folder", FOLDERS)
def test_the_rendering_is_kubectl_kustomize(folder):
    if shutil.which("kubectl") is None:
        pytest.skip("kubectl is not installed: the schema test still validates this rendering")
    rendered = subprocess.run(
        ["kubectl", "kustomize", KUBERNETES / folder], capture_output=True, text=True, check=True
    ).stdout
    by_name = lambda objects: sorted(objects, key=lambda o: (o["kind"], o["metadata"]["name"]))  # noqa: E731
    assert by_name(d for d in yaml.safe_load_all(rendered) if d) == by_name(
        render(KUBERNETES / folder)
    )


def test_the_pods_are_probed_sized_and_configured_as_the_service_expects():
    objects = render(KUBERNETES / "base")
    deployment = _one(objects, "Deployment")
    pod = deployment["spec"]["template"]
    container = pod["spec"]["containers"][0]
    assert container["readinessProbe"]["httpGet"]["path"] == "/readyz"
    assert container["livenessProbe"]["httpGet"]["path"] == "/healthz"
    defaults = ServerSettings.model_fields
    ports = {p["name"]: p["containerPort"] for p in container["ports"]}
    assert ports == {"http": defaults["http_port"].default, "grpc": defaults["grpc_port"].default}
    env = {e["name"]: e for e in container["env"]}
    assert {name.removeprefix("GRASPD_").lower() for name in env} <= set(defaults)
    assert env["GRASPD_API_KEY"]["valueFrom"]["secretKeyRef"]["name"] == "graspd-api-key"
    [cells] = [m for m in container["volumeMounts"] if m["name"] == "cells"]
    assert cells["mountPath"] == env["GRASPD_CELLS"]["value"]
    assert _one(objects, "ConfigMap", "graspd-cells")

    mebibytes = {"Mi": 1, "Gi": 1024}
    memory = {
        k: int(v[:-2]) * mebibytes[v[-2:]]
        for k, v in container["resources"].items()
        for v in [v["memory"]]
    }
    assert MEASURED_IDLE_MIB < memory["requests"] <= memory["limits"]
    per_request_megapixels = (
        memory["limits"] / 2 / 1e6 * 2**20 / 135 / int(env["GRASPD_WORKERS"]["value"])
    )
    assert per_request_megapixels > 2 * 3.2, (
        "two 2064 x 1544 views must fit the budget the limit sets"
    )
    grace = deployment["spec"]["template"]["spec"]["terminationGracePeriodSeconds"]
    assert grace > defaults["grace_s"].default

    labels = pod["metadata"]["labels"]
    for service in (o for o in objects if o["kind"] == "Service"):
        assert service["spec"]["selector"].items() <= labels.items()
        assert {p["targetPort"] for p in service["spec"]["ports"]} <= set(ports)
    assert _one(objects, "Service", "graspd-grpc")["spec"]["clusterIP"] == "None"
    assert _one(objects, "PodDisruptionBudget")["spec"]["selector"]["matchLabels"].items() <= (
        labels.items()
    )
    hpa = _one(objects, "HorizontalPodAutoscaler")
    assert hpa["spec"]["scaleTargetRef"]["name"] == deployment["metadata"]["name"]
    assert hpa["spec"]["minReplicas"] >= 2, "one replica could not survive its own rollout"


def test_the_gpu_overlay_asks_for_a_gpu_and_refuses_to_run_without_one():
    container = _one(render(KUBERNETES / "overlays/gpu"), "Deployment")["spec"]["template"]["spec"][
        "containers"
    ][0]
    env = {e["name"]: e.get("value") for e in container["env"]}
    assert env["GRASPD_DEVICE"] == "cuda" and container["image"].endswith(":gpu")
    assert container["resources"]["limits"]["nvidia.com/gpu"] == 1
    base = _one(render(KUBERNETES / "base"), "Deployment")["spec"]["template"]["spec"][
        "containers"
    ][0]
    assert {e["name"] for e in base["env"]} == set(env), (
        "the patch replaced a setting, not the device"
    )


def test_the_in_flight_autoscaler_reads_a_metric_the_service_exports():
    hpa = _one(render(KUBERNETES / "overlays/in-flight-hpa"), "HorizontalPodAutoscaler")
    [metric] = hpa["spec"]["metrics"]
    name = metric["pods"]["metric"]["name"]
    assert f"# TYPE {name} gauge" in Metrics().exposition().decode()
    rules = yaml.safe_load(
        (KUBERNETES / "overlays/in-flight-hpa/prometheus-adapter-rules.yaml").read_text()
    )
    assert rules["rules"]["custom"][0]["name"]["as"] == name
