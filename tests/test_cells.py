"""Cell profiles: the schema, commissioning (`graspd cell init` / `check`), the server's
--cells folder reloaded without a restart, and requests that name their cell and send only
their images, over HTTP and gRPC."""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import replace
from pathlib import Path

import grpc
import httpx
import numpy as np
import open3d as o3d
import pytest

from service.api.pb.graspd.v1 import graspd_pb2, graspd_pb2_grpc
from service.api.proto_convert import to_proto
from service.api.schemas import DetectOptions, DetectResponse
from service.cli.graspd import main as graspd
from service.client import ClientError, GraspdClient, load_request
from service.core.cell import Cell, Workspace, load_cell, parse_cell, write_cell
from service.core.errors import BinNotFoundError, CellProfileError, ErrorKind, UnknownCellError
from service.core.geometry import make_transform
from service.core.scene import PosePrior, View, load_scene, write_scene
from service.grasping.detector import pose_matrix
from service.perception.localization.mesh_fit import localize_mesh
from service.perception.localization.mesh_model import load_bin_mesh
from service.perception.pipeline import fuse_views
from service.serve.cells import CellRegistry
from training.sim.hard_cases import hard_case
from training.sim.render import inner_surface_mesh

SEED = 4


@pytest.fixture(scope="module")
def cell_scene(tmp_path_factory) -> tuple[Path, np.ndarray]:
    """A rendered bin scene folder (size given, no pose) and the bin's true pose."""
    rendered = hard_case("plain", SEED)
    folder = write_scene(tmp_path_factory.mktemp("cell") / "scene", rendered.scene)
    return folder, rendered.T_world_bin


@pytest.fixture(scope="module")
def cells(tmp_path_factory, cell_scene) -> Path:
    """A --cells folder with `line1` commissioned from the scene by `graspd cell init`."""
    folder = tmp_path_factory.mktemp("cells")
    assert graspd(["cell", "init", str(cell_scene[0]), "--out", str(folder / "line1.json")]) == 0
    return folder


def _moved(scene_folder: Path, out: Path, shift_m: tuple[float, float, float]) -> Path:
    """The same scene with the bin moved by `shift_m` in the world (the cameras' extrinsics
    moved by it, which the world sees as the bin moving the other way round)."""
    scene = load_scene(scene_folder)
    T = make_transform(np.eye(3), -np.asarray(shift_m))
    views = [replace(v, T_world_camera=T @ v.T_world_camera) for v in scene.views]
    return write_scene(out, replace(scene, views=views))


def _images_only(scene_folder: Path, out: Path) -> Path:
    """The scene's images without its scene.json: what a cell's camera sends."""
    out.mkdir(parents=True)
    for image in scene_folder.glob("*.png"):
        shutil.copy(image, out / image.name)
    return out


def test_commissioning_writes_a_profile_and_a_picture(cells, cell_scene):
    profile = load_cell(cells / "line1.json")
    T_true = cell_scene[1]
    T = np.asarray(profile.pose.T_world_bin)
    assert np.linalg.norm(T[:3, 3] - T_true[:3, 3]) < 0.005
    assert profile.container.kind == "bin" and profile.container.height_m is not None
    assert profile.cameras[0].color == "view.color.png"
    assert profile.commissioning.confidence > 0.6
    assert (cells / "line1.png").stat().st_size > 1000


def test_cell_check_reports_drift_and_updates(cells, cell_scene, tmp_path, capsys):
    profile = cells / "line1.json"
    check = tmp_path / "line1.json"
    shutil.copy(profile, check)
    nudged = _moved(cell_scene[0], tmp_path / "nudged", (0.02, 0.0, 0.0))
    assert graspd(["cell", "check", str(check), str(nudged), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert abs(report["moved_m"] - 0.02) < 0.004 and report["within_window"]

    moved = _moved(cell_scene[0], tmp_path / "moved", (0.0, 0.09, 0.0))
    assert graspd(["cell", "check", str(check), str(moved)]) == 3
    assert "BEYOND its window" in capsys.readouterr().out
    assert graspd(["cell", "check", str(check), str(moved), "--update"]) == 0
    assert graspd(["cell", "check", str(check), str(moved), "--json"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["moved_m"] < 0.003


def test_cell_check_takes_images_without_a_scene_json(cells, cell_scene, tmp_path, capsys):
    images = _images_only(cell_scene[0], tmp_path / "images")
    assert graspd(["cell", "check", str(cells / "line1.json"), str(images), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["moved_m"] < 0.003


def test_init_refuses_a_bad_name_and_a_scene_with_no_bin(tmp_path, cell_scene, capsys):
    assert graspd(["cell", "init", str(cell_scene[0]), "--out", str(tmp_path / "a b.json")]) == 2
    assert "NAME.json" in capsys.readouterr().err
    empty = load_scene(cell_scene[0])
    views = [View(v.color, np.zeros_like(v.depth_m), v.K, v.T_world_camera) for v in empty.views]
    folder = write_scene(tmp_path / "nothing", replace(empty, views=views))
    assert graspd(["cell", "init", str(folder), "--out", str(tmp_path / "x.json")]) == 3
    assert "bin not found" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()


def test_a_profile_names_the_field_that_is_wrong(cells):
    raw = json.loads((cells / "line1.json").read_text())
    with pytest.raises(CellProfileError, match=r"here\.json: contaner: Extra inputs"):
        parse_cell(json.dumps({**raw, "contaner": {}}), "here.json")
    raw["cameras"] = raw["cameras"] * 2
    del raw["cameras"][1]["camera_to_world"]
    with pytest.raises(CellProfileError, match="camera_to_world"):
        parse_cell(json.dumps(raw), "here.json")
    with pytest.raises(ValueError, match="must lie below"):
        Workspace(min_m=(0, 0, 0), max_m=(0.1, -0.1, 0.1))


def test_a_request_scene_wins_over_the_profile(cells):
    profile = load_cell(cells / "line1.json")
    completed = profile.scene_json({"bin": {"length_m": 0.5}})
    assert completed["bin"] == {"length_m": 0.5} and completed["views"][0]["color"]
    fixed = profile.model_copy(update={"pose": profile.pose.model_copy(update={"fixed": True})})
    assert fixed.scene_json(None)["bin_pose"] == profile.pose.T_world_bin
    assert fixed.prior() is None and profile.prior() is not None


def test_the_registry_reloads_and_keeps_the_last_valid_version(cells, tmp_path):
    folder = tmp_path / "cells"
    folder.mkdir()
    shutil.copy(cells / "line1.json", folder / "line1.json")
    registry = CellRegistry(folder, rescan_s=0.0)
    assert registry.get("line1").profile.container.kind == "bin"
    with pytest.raises(UnknownCellError, match=r"no profile line2\.json .* \(known: line1\)"):
        registry.get("line2")
    profile = load_cell(folder / "line1.json")
    write_cell(folder / "line2.json", profile.model_copy(update={"description": "second"}))
    assert registry.get("line2").profile.description == "second"
    (folder / "line1.json").write_text("{broken")
    os.utime(folder / "line1.json", ns=(1, time.time_ns() + 10**9))
    assert registry.get("line1").profile.container.kind == "bin"
    entry = next(e for e in registry.entries() if e.name == "line1")
    assert entry.loaded and "not valid JSON" in entry.error
    (folder / "line2.json").unlink()
    with pytest.raises(UnknownCellError):
        registry.get("line2")
    with pytest.raises(CellProfileError, match="not valid JSON"):
        CellRegistry(folder)


def test_a_configmap_volume_update_is_reloaded(cells, tmp_path):
    """A Kubernetes ConfigMap volume as the kubelet writes it: NAME.json -> ..data/NAME.json,
    ..data -> a timestamped folder, and an update is a new folder with ..data swapped to it
    in one rename."""
    folder = tmp_path / "cells"
    folder.mkdir()
    profile = load_cell(cells / "line1.json")

    def publish(version: str, description: str) -> None:
        (folder / version).mkdir()
        write_cell(
            folder / version / "line1.json", profile.model_copy(update={"description": description})
        )
        (folder / "..data_tmp").symlink_to(version)
        (folder / "..data_tmp").rename(folder / "..data")

    publish("..2026_12_17_08_00_00.1", "first")
    (folder / "line1.json").symlink_to("..data/line1.json")
    registry = CellRegistry(folder, rescan_s=0.0)
    assert [e.name for e in registry.entries()] == ["line1"]
    assert registry.get("line1").profile.description == "first"
    publish("..2026_12_17_08_01_00.2", "second")
    assert registry.get("line1").profile.description == "second"


@pytest.mark.slow
def test_requests_name_their_cell_over_http_and_grpc(start_servers, cells, cell_scene, tmp_path):
    servers = start_servers(cells=cells)
    http = f"http://127.0.0.1:{servers.http_port}"
    images = _images_only(cell_scene[0], tmp_path / "images")
    request = load_request(images, DetectOptions(top_k=3), cell="line1")
    assert request.scene is None
    over_http = GraspdClient(http).detect(request)
    with GraspdClient(f"grpc://127.0.0.1:{servers.grpc_port}") as client:
        over_grpc = client.detect(request)
    strip = {"request_id", "timings_ms"}
    assert over_http.model_dump(exclude=strip) == over_grpc.model_dump(exclude=strip)
    assert over_http.grasps and over_http.bin.localized and not over_http.bin.suspect
    T = pose_matrix(over_http.bin.pose_world)
    assert np.linalg.norm(T[:3, 3] - cell_scene[1][:3, 3]) < 0.005
    assert over_http.timings_ms["localize"] < 1000

    files = {p.name: (p.name, p.read_bytes()) for p in images.iterdir()}
    reply = httpx.post(f"{http}/v1/detect", files=files, data={"cell": "line1"}, timeout=60)
    assert reply.status_code == 200, reply.text
    assert DetectResponse.model_validate_json(reply.content).bin.localized

    listed = httpx.get(f"{http}/v1/cells").json()
    assert listed["cells"][0]["name"] == "line1" and listed["cells"][0]["loaded"]


@pytest.mark.slow
def test_an_unknown_cell_is_a_clear_404_and_not_found(start_servers, cells, sample_scene):
    servers = start_servers(cells=cells)
    request = load_request(sample_scene, cell="line9")
    with pytest.raises(ClientError) as raised:
        GraspdClient(f"http://127.0.0.1:{servers.http_port}").detect(request)
    assert raised.value.kind is ErrorKind.UNKNOWN_CELL and raised.value.status == 404
    assert "line9" in raised.value.message and "known: line1" in raised.value.message
    channel = grpc.insecure_channel(f"127.0.0.1:{servers.grpc_port}")
    with pytest.raises(grpc.RpcError) as failed:
        graspd_pb2_grpc.GraspdStub(channel).Detect(to_proto(request, graspd_pb2.DetectRequest))
    assert failed.value.code() == grpc.StatusCode.NOT_FOUND
    channel.close()
    reply = httpx.post(
        f"http://127.0.0.1:{servers.http_port}/v1/detect", json={"images": {}}, timeout=30
    )
    assert reply.status_code == 422 and "a scene (scene.json) or a cell" in reply.text


@pytest.mark.slow
def test_a_cell_added_while_serving_is_served(start_servers, cells, cell_scene, tmp_path):
    folder = tmp_path / "cells"
    folder.mkdir()
    servers = start_servers(cells=folder)
    http = f"http://127.0.0.1:{servers.http_port}"
    assert httpx.get(f"{http}/v1/cells").json()["cells"] == []
    profile = load_cell(cells / "line1.json")
    workspace = Workspace(min_m=(0.0, -1.0, -1.0), max_m=(1.0, 1.0, 1.0))
    narrow = profile.end_effectors.gripper.model_copy(update={"max_opening_m": 0.03})
    effectors = profile.end_effectors.model_copy(update={"gripper": narrow})
    write_cell(
        folder / "half.json",
        profile.model_copy(update={"workspace": workspace, "end_effectors": effectors}),
    )
    request = load_request(cell_scene[0], DetectOptions(top_k=10), cell="half")
    deadline = time.monotonic() + 5
    while True:
        try:
            response = GraspdClient(http).detect(request)
            break
        except ClientError as error:
            assert error.kind is ErrorKind.UNKNOWN_CELL and time.monotonic() < deadline
            time.sleep(0.2)
    assert response.grasps
    assert all(g.contact_bin.x >= 0 for g in response.grasps)
    assert all(g.width_m <= 0.03 for g in response.grasps if g.end_effector == "gripper")
    whole = GraspdClient(http).detect(load_request(cell_scene[0], DetectOptions(top_k=10)))
    assert any(g.contact_bin.x < 0 for g in whole.grasps)


def test_a_fixed_cell_skips_localization(cells, cell_scene, tmp_path):
    from service.grasping.detector import Detector

    profile = load_cell(cells / "line1.json")
    fixed = profile.model_copy(update={"pose": profile.pose.model_copy(update={"fixed": True})})
    images = _images_only(cell_scene[0], tmp_path / "images")
    request = load_request(images, DetectOptions(end_effectors=["suction"]), cell="fixed")
    response = Detector(None, {"suction": "baseline", "gripper": "baseline"}).detect(
        request, Cell("fixed", fixed)
    )
    assert not response.bin.localized
    assert np.allclose(pose_matrix(response.bin.pose_world), profile.pose.T_world_bin, atol=1e-4)


def _divided_bin(folder: Path, seed: int) -> tuple[Path, Path, np.ndarray]:
    """A rendered bin with a divider (no box model fits it), its scene folder without a size,
    and the mesh of its inner surfaces as a cell would give it."""
    rendered = hard_case("compartments, the bin given as a mesh", seed)
    scene = write_scene(folder / "scene", replace(rendered.scene, bin_size_m=(None,) * 3))
    mesh = folder / "divided.ply"
    o3d.io.write_triangle_mesh(str(mesh), inner_surface_mesh(rendered.geometry))
    return scene, mesh, rendered.T_world_bin


def test_a_mesh_container_is_registered_without_and_with_a_prior(tmp_path):
    scene_folder, mesh_file, T_true = _divided_bin(tmp_path, 1)
    scene = load_scene(scene_folder)
    cloud = fuse_views(scene.views, 4.0)
    mesh = load_bin_mesh(mesh_file)
    assert np.allclose(mesh.size_m, (0.6, 0.4, 0.23), atol=0.002)
    T_prior = T_true.copy()
    T_prior[:3, 3] += (0.015, -0.01, 0.0)
    for prior in (None, PosePrior(T_prior, 0.05, np.radians(5))):
        fit = localize_mesh(cloud.points, cloud.view_ids, scene.views, mesh, prior=prior)
        assert np.linalg.norm(fit.T_world_bin[:3, 3] - T_true[:3, 3]) < 0.01
        assert fit.T_world_bin[:3, 0] @ T_true[:3, 0] > np.cos(np.radians(1))
        assert fit.confidence > 0.6 and not fit.suspect
    far = T_true.copy()
    far[:3, 3] += (0.3, 0.0, 0.0)
    with pytest.raises(BinNotFoundError, match="window"):
        localize_mesh(
            cloud.points, cloud.view_ids, scene.views, mesh, prior=PosePrior(far, 0.05, 0.1)
        )


def test_a_mesh_in_millimetres_or_broken_is_refused(tmp_path):
    big = o3d.geometry.TriangleMesh.create_box(600.0, 400.0, 230.0)
    o3d.io.write_triangle_mesh(str(tmp_path / "mm.ply"), big)
    with pytest.raises(CellProfileError, match="millimetres"):
        load_bin_mesh(tmp_path / "mm.ply")
    (tmp_path / "junk.stl").write_text("solid nothing")
    with pytest.raises(CellProfileError, match="not a readable triangle mesh"):
        load_bin_mesh(tmp_path / "junk.stl")


@pytest.mark.slow
def test_a_mesh_cell_commissioned_and_served(start_servers, tmp_path, capsys):
    scene_folder, mesh_file, T_true = _divided_bin(tmp_path, 2)
    cells = tmp_path / "cells"
    out = cells / "divided.json"
    assert (
        graspd(["cell", "init", str(scene_folder), "--out", str(out), "--mesh", str(mesh_file)])
        == 0
    )
    profile = load_cell(out)
    assert profile.mesh == "divided.ply" and (cells / "divided.ply").is_file()
    servers = start_servers(cells=cells)
    images = _images_only(scene_folder, tmp_path / "images")
    response = GraspdClient(f"http://127.0.0.1:{servers.http_port}").detect(
        load_request(images, DetectOptions(top_k=5), cell="divided")
    )
    assert response.bin.localized and not response.bin.suspect
    T = pose_matrix(response.bin.pose_world)
    assert np.linalg.norm(T[:3, 3] - T_true[:3, 3]) < 0.01
    listed = httpx.get(f"http://127.0.0.1:{servers.http_port}/v1/cells").json()["cells"]
    assert "mesh divided.ply" in listed[0]["container"]
