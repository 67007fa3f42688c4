"""The service over real HTTP and gRPC servers on 127.0.0.1, with real clients: grasps on
rendered and real scenes, streaming, concurrency, keys, TLS, deadlines, every bad-input class."""

from __future__ import annotations

import io
import json
import subprocess
import threading
from concurrent.futures import ThreadPoolExecutor

import grpc
import httpx
import numpy as np
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc
from PIL import Image

from service.api.pb.graspd.v1 import graspd_pb2, graspd_pb2_grpc
from service.api.proto_convert import from_proto, to_proto
from service.api.schemas import DetectOptions, DetectRequest, DetectResponse, StreamResult
from service.client import ClientError, GraspdClient, load_request
from service.core.config import SuctionCup
from service.core.scene import encode_depth_png, write_scene
from service.grasping.detector import pose_matrix

pytestmark = pytest.mark.slow


def http_url(servers) -> str:
    return f"http://127.0.0.1:{servers.http_port}"


def grpc_url(servers) -> str:
    return f"grpc://127.0.0.1:{servers.grpc_port}"


def post(servers, request: DetectRequest, **headers) -> httpx.Response:
    return httpx.post(
        f"{http_url(servers)}/v1/detect",
        content=request.model_dump_json(exclude_none=True),
        headers={"Content-Type": "application/json", **headers},
        timeout=60,
    )


def assert_error(reply: httpx.Response, status: int, kind: str, *words: str) -> str:
    assert reply.status_code == status, reply.text
    error = reply.json()["error"]
    assert error["kind"] == kind
    for word in words:
        assert word in error["message"], error["message"]
    return error["message"]


def check_grasps(response: DetectResponse, effectors: set[str]) -> None:
    """Ranked best first (by pick rate where every grasp has one, else by score; each end
    effector by score), unit quaternions, the frames consistent, the tool's axes as
    documented, inside the bin."""
    assert response.grasps
    assert {g.end_effector for g in response.grasps} == effectors
    assert [g.rank for g in response.grasps] == list(range(1, len(response.grasps) + 1))
    rates = [g.pick_rate for g in response.grasps]
    key = [g.score for g in response.grasps]
    if all(rates):
        key = [r.rate for r in rates]
    assert key == sorted(key, reverse=True)
    for effector in effectors:
        scores = [g.score for g in response.grasps if g.end_effector == effector]
        assert scores == sorted(scores, reverse=True)
    T_world_bin = pose_matrix(response.bin.pose_world)
    L, W, H = response.bin.size_m
    for g in response.grasps:
        q = g.poses.bin.orientation
        assert abs(np.linalg.norm([q.x, q.y, q.z, q.w]) - 1) < 1e-4
        T_bin_tool = pose_matrix(g.poses.bin)
        np.testing.assert_allclose(T_world_bin @ T_bin_tool, pose_matrix(g.poses.world), atol=2e-4)
        assert abs(T_bin_tool[0, 3]) <= L / 2 and abs(T_bin_tool[1, 3]) <= W / 2
        assert -0.01 <= T_bin_tool[2, 3] <= H + 0.05
        approach = T_bin_tool[:3, 2]
        assert approach[2] < -0.5, "tools approach from above"
        if g.end_effector == "suction":  # within the cup's reach (45 degrees by default)
            assert -approach[2] >= np.cos(SuctionCup().max_tilt_rad) - 1e-6
        if g.end_effector == "gripper":
            assert 0 <= g.angle_index < 16 and 0 < g.width_m <= 0.07
            closing = T_bin_tool[:3, 1]
            np.testing.assert_allclose(
                closing, [-np.sin(g.angle_rad), np.cos(g.angle_rad), 0], atol=1e-5
            )
            np.testing.assert_allclose(approach, [0, 0, -1], atol=1e-5)
        else:
            assert g.angle_index is None and g.width_m is None
            c = g.contact_bin
            np.testing.assert_allclose(T_bin_tool[:3, 3], [c.x, c.y, c.z], atol=1e-4)
    for effector in effectors:
        positions = np.array(
            [pose_matrix(g.poses.bin)[:3, 3] for g in response.grasps if g.end_effector == effector]
        )
        gaps = np.linalg.norm(positions[:, None] - positions[None], axis=2)
        assert np.all(gaps[np.triu_indices(len(positions), 1)] >= 0.02 - 1e-6)


# --- grasps on rendered and real scenes, both interfaces -------------------------------------


def test_http_detect_sample_both_effectors(server, sample_scene):
    reply = post(server, load_request(sample_scene, request_id="sample-1"))
    assert reply.status_code == 200, reply.text
    response = DetectResponse.model_validate_json(reply.content)
    assert response.request_id == "sample-1"
    check_grasps(response, {"suction", "gripper"})
    assert len([g for g in response.grasps if g.end_effector == "suction"]) == 5
    assert response.scorers["suction"].scorer == "model"
    assert len(response.scorers["suction"].version) == 12
    assert response.scorers["gripper"].scorer == "hybrid"
    assert len(response.scorers["gripper"].version) == 12
    assert response.bin.localized and response.bin.fit_quality > 0.9
    assert {"decode", "localize", "suction", "gripper", "total"} <= set(response.timings_ms)


@pytest.mark.parametrize("scene", ["arc-suction", "arc-twocam"])
def test_grpc_and_http_agree_on_real_scenes(server, realdata, scene):
    request = load_request(realdata / scene, DetectOptions(top_k=3))
    with GraspdClient(grpc_url(server)) as client:
        over_grpc = client.detect(request)
    over_http = GraspdClient(http_url(server)).detect(request)
    check_grasps(over_grpc, {"suction", "gripper"})
    assert over_grpc.bin.localized and over_grpc.bin.fit_quality >= 0.3
    strip = {"request_id", "timings_ms"}
    assert over_grpc.model_dump(exclude=strip) == over_http.model_dump(exclude=strip)


def test_the_random_control_scorer_says_what_it_is(sample_scene, start_servers):
    servers = start_servers(suction_scorer="random", gripper_scorer="random", warmup=False)
    client = GraspdClient(http_url(servers))
    first, again = client.detect(sample_scene), client.detect(sample_scene)
    assert {e: s.scorer for e, s in first.scorers.items()} == {
        "suction": "random",
        "gripper": "random",
    }
    assert sum("scorer random: an evaluation control" in w for w in first.warnings) == 2
    assert [g.contact_bin for g in first.grasps] == [g.contact_bin for g in again.grasps]
    check_grasps(first, {"suction", "gripper"})


def test_gripper_network_on_a_rendered_two_view_scene(rendered, tmp_path, start_servers):
    servers = start_servers(gripper_scorer="auto", warmup=False)
    truth = rendered(5, num_objects=10, num_views=2)
    folder = write_scene(tmp_path / "scene", truth.scene)
    response = GraspdClient(grpc_url(servers)).detect(folder, DetectOptions(camera_view=1))
    check_grasps(response, {"suction", "gripper"})
    assert response.scorers["gripper"].scorer == "model"
    error = np.linalg.norm(pose_matrix(response.bin.pose_world)[:3, 3] - truth.T_world_bin[:3, 3])
    assert error < 0.005
    T_camera_world = np.linalg.inv(truth.scene.views[1].T_world_camera)
    for g in response.grasps:
        np.testing.assert_allclose(
            T_camera_world @ pose_matrix(g.poses.world), pose_matrix(g.poses.camera), atol=2e-4
        )


def test_multipart_upload_matches_json(server, sample_scene):
    files = {
        name: (name, (sample_scene / name).read_bytes())
        for name in ("view.color.png", "view.depth.png")
    }
    files["scene"] = ("scene.json", (sample_scene / "scene.json").read_bytes())
    reply = httpx.post(
        f"{http_url(server)}/v1/detect",
        files=files,
        data={"options": json.dumps({"end_effectors": ["suction"], "top_k": 2})},
        timeout=60,
    )
    assert reply.status_code == 200, reply.text
    multipart = DetectResponse.model_validate_json(reply.content)
    as_json = GraspdClient(http_url(server)).detect(
        sample_scene, DetectOptions(end_effectors=["suction"], top_k=2)
    )
    assert [g.model_dump() for g in multipart.grasps] == [g.model_dump() for g in as_json.grasps]
    assert len(multipart.grasps) == 2


def test_picture_and_frames_option(server, sample_scene):
    options = DetectOptions(picture=True, frames=["camera"], end_effectors=["gripper"], top_k=3)
    response = GraspdClient(http_url(server)).detect(sample_scene, options)
    image = Image.open(io.BytesIO(response.picture_png))
    assert image.format == "PNG" and image.size == (640, 480)
    original = np.asarray(Image.open(sample_scene / "view.color.png").convert("RGB"))
    assert np.mean(np.any(np.asarray(image.convert("RGB")) != original, axis=2)) > 0.001
    for g in response.grasps:
        assert g.poses.camera is not None and g.poses.bin is None and g.poses.world is None


def test_options_bin_pose_skips_localization(server, realdata):
    first = GraspdClient(http_url(server)).detect(
        realdata / "arc-suction", DetectOptions(top_k=1, end_effectors=["suction"])
    )
    given = GraspdClient(http_url(server)).detect(
        realdata / "arc-suction",
        DetectOptions(
            top_k=1,
            end_effectors=["suction"],
            bin_pose=first.bin.pose_world,
            bin_size={
                "length_m": first.bin.size_m[0],
                "width_m": first.bin.size_m[1],
                "height_m": first.bin.size_m[2],
            },
        ),
    )
    assert not given.bin.localized and first.bin.localized
    assert "localize" in given.timings_ms and given.timings_ms["localize"] < 5


def test_avoid_regions_drop_the_grasps_inside_them_over_both_interfaces(server, sample_scene):
    """A failed pick's position sent back: that end effector's grasps leave it, the other's do
    not move, gRPC and HTTP agree, and a region over the whole bin leaves a warning, not a
    silent empty answer."""
    client = GraspdClient(http_url(server))
    first = client.detect(sample_scene, DetectOptions(top_k=3, frames=["world", "bin"]))
    failed = next(g for g in first.grasps if g.end_effector == "suction").poses.world.position
    avoid = [{"position_world": failed.model_dump(), "end_effectors": ["suction"]}]
    request = load_request(
        sample_scene, DetectOptions(top_k=3, frames=["world", "bin"], avoid=avoid)
    )
    again = client.detect(request)
    check_grasps(again, {"suction", "gripper"})
    at = np.array([failed.x, failed.y, failed.z])
    for g in again.grasps:
        distance = np.linalg.norm(pose_matrix(g.poses.world)[:3, 3] - at)
        if g.end_effector == "suction":
            assert distance > 0.03
    grippers = [g.model_dump(exclude={"rank"}) for g in first.grasps if g.end_effector == "gripper"]
    assert grippers == [
        g.model_dump(exclude={"rank"}) for g in again.grasps if g.end_effector == "gripper"
    ]
    with GraspdClient(grpc_url(server)) as grpc_client:
        over_grpc = grpc_client.detect(request)
    strip = {"request_id", "timings_ms"}
    assert over_grpc.model_dump(exclude=strip) == again.model_dump(exclude=strip)

    centre = pose_matrix(first.bin.pose_world)[:3, 3]
    everywhere = [
        {"position_world": dict(zip("xyz", centre.tolist(), strict=True)), "radius_m": 0.5}
    ]
    none = client.detect(sample_scene, DetectOptions(end_effectors=["gripper"], avoid=everywhere))
    assert not none.grasps
    assert any("options.avoid" in w and "gripper" in w for w in none.warnings), none.warnings


# --- streaming and concurrency -----------------------------------------------------------------


def test_stream_of_20_with_two_bad_scenes(server, sample_scene):
    good = load_request(sample_scene, DetectOptions(end_effectors=["suction"], top_k=1))
    bad = good.model_copy(update={"images": {"view.color.png": b"not an image"}})
    requests = [
        (bad if i in (6, 13) else good).model_copy(update={"request_id": f"cycle-{i}"})
        for i in range(20)
    ]
    with grpc.insecure_channel(f"127.0.0.1:{server.grpc_port}") as channel:
        stub = graspd_pb2_grpc.GraspdStub(channel)
        replies = list(
            stub.DetectStream(iter([to_proto(r, graspd_pb2.DetectRequest) for r in requests]))
        )
    results = [from_proto(r, StreamResult) for r in replies]
    assert [r.request_id for r in results] == [f"cycle-{i}" for i in range(20)]
    for i, r in enumerate(results):
        if i in (6, 13):
            assert r.result is None and r.error.kind == "invalid_scene"
            assert "view.color.png" in r.error.message
        else:
            assert r.error is None and len(r.result.grasps) == 1


def test_eight_concurrent_http_clients(server, sample_scene):
    request = load_request(sample_scene, DetectOptions(end_effectors=["suction"], top_k=1))
    barrier = threading.Barrier(8)

    def one(i: int) -> tuple[int, str]:
        barrier.wait()
        reply = post(server, request.model_copy(update={"request_id": f"c{i}"}))
        return reply.status_code, reply.json().get("request_id", "")

    with ThreadPoolExecutor(8) as pool:
        outcomes = list(pool.map(one, range(8)))
    assert outcomes == [(200, f"c{i}") for i in range(8)]


def test_full_queue_answers_busy(sample_scene, start_servers):
    servers = start_servers(workers=1, queue=0, warmup=False)
    request = load_request(sample_scene)
    barrier = threading.Barrier(4)

    def one(_):
        barrier.wait()
        return post(servers, request).status_code

    with ThreadPoolExecutor(4) as pool:
        statuses = sorted(pool.map(one, range(4)))
    assert 200 in statuses and 503 in statuses, statuses
    reply = httpx.get(f"{http_url(servers)}/metrics")
    assert 'graspd_errors_total{kind="busy"}' in reply.text

    barrier = threading.Barrier(4)

    def one_grpc(_):
        barrier.wait()
        try:
            GraspdClient(grpc_url(servers)).detect(request)
        except ClientError as exc:
            return exc.kind
        return "OK"

    with ThreadPoolExecutor(4) as pool:
        codes = set(pool.map(one_grpc, range(4)))
    assert codes == {"OK", "busy"}, codes


# --- health, models, metrics, OpenAPI, reflection ------------------------------------------------


def test_health_models_metrics_openapi(server, sample_scene):
    base = http_url(server)
    assert httpx.get(f"{base}/healthz").json() == {"status": "ok"}
    assert httpx.get(f"{base}/readyz").json() == {"status": "ready"}
    models = httpx.get(f"{base}/v1/models").json()
    assert models["cards"]["suction"]["effector"] == "suction"
    assert models["scorers"]["gripper"]["scorer"] == "hybrid"
    post(server, load_request(sample_scene, DetectOptions(end_effectors=["suction"], top_k=1)))
    broken = load_request(sample_scene).model_copy(update={"scene": {"format": "scene/v1"}})
    post(server, broken)
    text = httpx.get(f"{base}/metrics").text
    assert 'graspd_requests_total{interface="http",outcome="ok"}' in text
    assert 'graspd_errors_total{kind="invalid_scene"}' in text
    assert 'graspd_stage_seconds_bucket{le="0.5",stage="localize"}' in text
    spec = httpx.get(f"{base}/openapi.json").json()
    content = spec["paths"]["/v1/detect"]["post"]["requestBody"]["content"]
    assert {"application/json", "multipart/form-data"} <= set(content)
    assert {"DetectRequest", "DetectResponse", "ErrorResponse"} <= set(
        spec["components"]["schemas"]
    )


def test_grpc_health_and_reflection(server):
    from grpc_reflection.v1alpha import reflection_pb2, reflection_pb2_grpc

    with grpc.insecure_channel(f"127.0.0.1:{server.grpc_port}") as channel:
        health = health_pb2_grpc.HealthStub(channel)
        for name in ("", "graspd.v1.Graspd"):
            status = health.Check(health_pb2.HealthCheckRequest(service=name)).status
            assert status == health_pb2.HealthCheckResponse.SERVING
        stub = reflection_pb2_grpc.ServerReflectionStub(channel)
        reply = next(
            stub.ServerReflectionInfo(
                iter([reflection_pb2.ServerReflectionRequest(list_services="")])
            )
        )
        names = {s.name for s in reply.list_services_response.service}
        assert "graspd.v1.Graspd" in names and "grpc.health.v1.Health" in names


# --- security: API key, TLS, deadlines -----------------------------------------------------------


def test_api_key_is_required_when_set(sample_scene, start_servers):
    servers = start_servers(api_key="s3cret", warmup=False)
    request = load_request(sample_scene, DetectOptions(end_effectors=["suction"], top_k=1))
    assert_error(post(servers, request), 401, "unauthenticated", "X-API-Key")
    assert_error(post(servers, request, **{"X-API-Key": "wrong"}), 401, "unauthenticated")
    assert post(servers, request, **{"X-API-Key": "s3cret"}).status_code == 200
    assert httpx.get(f"{http_url(servers)}/healthz").status_code == 200
    assert httpx.get(f"{http_url(servers)}/v1/models").status_code == 401
    with pytest.raises(ClientError) as refused:
        GraspdClient(grpc_url(servers)).detect(request)
    assert refused.value.kind == "unauthenticated"
    assert GraspdClient(grpc_url(servers), api_key="s3cret").detect(request).grasps


def test_grpc_over_tls(tmp_path, sample_scene, start_servers):
    key, cert = tmp_path / "key.pem", tmp_path / "cert.pem"
    subprocess.run(
        [
            "openssl",
            "req",
            "-x509",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-days",
            "1",
            "-keyout",
            str(key),
            "-out",
            str(cert),
            "-subj",
            "/CN=localhost",
            "-addext",
            "subjectAltName=DNS:localhost,IP:127.0.0.1",
        ],
        check=True,
        capture_output=True,
    )
    servers = start_servers(grpc_tls_cert=cert, grpc_tls_key=key, warmup=False)
    request = load_request(sample_scene, DetectOptions(end_effectors=["suction"], top_k=1))
    url = f"grpcs://localhost:{servers.grpc_port}"
    with GraspdClient(url, root_certificates=cert.read_bytes()) as client:
        assert client.detect(request).grasps
    with pytest.raises(ClientError), GraspdClient(grpc_url(servers), timeout_s=5) as plain:
        plain.detect(request)


def test_deadlines_are_honoured(server, sample_scene):
    request = load_request(sample_scene)
    assert_error(post(server, request, **{"X-Timeout-Ms": "1"}), 504, "deadline_exceeded")
    assert_error(post(server, request, **{"X-Timeout-Ms": "soon"}), 422, "invalid_request")
    with pytest.raises(ClientError) as late:
        GraspdClient(grpc_url(server), timeout_s=0.05).detect(request)
    assert late.value.kind == "deadline_exceeded"


# --- bad input: every class, both interfaces -----------------------------------------------------


def _png(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format="PNG")
    return buffer.getvalue()


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def _pickled_npy() -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    return buffer.getvalue()


def _with(request: DetectRequest, scene: dict | None = None, **images: bytes) -> DetectRequest:
    updated = dict(request.images)
    updated.update({k.replace("_", "."): v for k, v in images.items()})
    return request.model_copy(update={"images": updated, "scene": scene or request.scene})


def _depth_npy_scene(request: DetectRequest) -> dict:
    scene = json.loads(json.dumps(request.scene))
    scene["views"][0]["depth"] = "depth.npy"
    return scene


BAD = {
    "mismatched image sizes": (
        lambda r: _with(r, view_color_png=_png(np.zeros((240, 320, 3), np.uint8))),
        400,
        "invalid_scene",
        "pixel-aligned",
    ),
    "wrong depth dtype": (
        lambda r: _with(r, view_depth_png=_png(np.zeros((480, 640), np.uint8))),
        400,
        "invalid_scene",
        "16-bit",
    ),
    "wrong npy dtype": (
        lambda r: _with(r, _depth_npy_scene(r), depth_npy=_npy(np.zeros((480, 640), np.int32))),
        400,
        "invalid_scene",
        "float32",
    ),
    "pickled npy": (
        lambda r: _with(r, _depth_npy_scene(r), depth_npy=_pickled_npy()),
        400,
        "invalid_scene",
        "allow_pickle",
    ),
    "image over the pixel limit": (
        lambda r: _with(r, view_color_png=_png(np.zeros((3100, 4100), np.uint8))),
        400,
        "invalid_scene",
        "pixels",
    ),
    "undecodable image": (
        lambda r: _with(r, view_color_png=b"\x89PNG\r\n\x1a\n garbage"),
        400,
        "invalid_scene",
        "not a decodable image",
    ),
    "all-zero depth": (
        lambda r: _with(r, view_depth_png=encode_depth_png(np.zeros((480, 640)))),
        422,
        "bin_not_found",
        "",
    ),
    "NaN depth": (
        lambda r: _with(
            r, _depth_npy_scene(r), depth_npy=_npy(np.full((480, 640), np.nan, np.float32))
        ),
        422,
        "bin_not_found",
        "",
    ),
    "absurd intrinsics": (
        lambda r: _with(
            r,
            {
                **r.scene,
                "views": [
                    {
                        **r.scene["views"][0],
                        "intrinsics": {"fx": 1e9, "fy": 600, "cx": 320, "cy": 240},
                    }
                ],
            },
        ),
        400,
        "invalid_scene",
        "fx",
    ),
    "missing field": (
        lambda r: _with(r, {k: v for k, v in r.scene.items() if k != "views"}),
        400,
        "invalid_scene",
        "views",
    ),
    "image not uploaded": (
        lambda r: r.model_copy(update={"images": {"view.color.png": r.images["view.color.png"]}}),
        400,
        "invalid_scene",
        "view.depth.png",
    ),
    "bin not found": (
        lambda r: _with(
            r,
            {k: v for k, v in r.scene.items() if k != "bin_pose"},
            view_depth_png=encode_depth_png(np.full((480, 640), 1.0)),
        ),
        422,
        "bin_not_found",
        "",
    ),
    "camera view out of range": (
        lambda r: r.model_copy(update={"options": DetectOptions(camera_view=3)}),
        422,
        "invalid_request",
        "camera_view",
    ),
}

GRPC_CODE = {
    "invalid_scene": grpc.StatusCode.INVALID_ARGUMENT,
    "invalid_request": grpc.StatusCode.INVALID_ARGUMENT,
    "bin_not_found": grpc.StatusCode.FAILED_PRECONDITION,
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_scene_is_refused_clearly(server, sample_scene, case):
    make, status, kind, words = BAD[case]
    request = make(load_request(sample_scene))
    assert_error(post(server, request), status, kind, words)
    with (
        grpc.insecure_channel(f"127.0.0.1:{server.grpc_port}") as channel,
        pytest.raises(grpc.RpcError) as refused,
    ):
        graspd_pb2_grpc.GraspdStub(channel).Detect(
            to_proto(request, graspd_pb2.DetectRequest), timeout=60
        )
    assert refused.value.code() == GRPC_CODE[kind]
    assert words in refused.value.details()


@pytest.mark.parametrize(
    "body, words",
    [
        (b"{not json", "request body"),
        (b'{"scene": {}, "images": {"a": "!!"}}', "images.a"),
        (b'{"images": {}}', "scene"),
        (b'{"scene": {}, "options": {"top_k": 0}}', "options.top_k"),
        (b'{"scene": {}, "options": {"end_effectors": ["vacuum"]}}', "end_effectors"),
        (b'{"scene": {}, "extra": 1}', "extra"),
        (b"[]", "request body"),
        (
            b'{"scene": {}, "options": {"avoid": [{"position_world": {"x": 0, "y": 0, "z": 0}, '
            b'"radius_m": 0}]}}',
            "options.avoid[0].radius_m",
        ),
        (b'{"scene": {}, "options": {"avoid": [{"radius_m": 0.1}]}}', "position_world"),
        (
            b'{"scene": {}, "options": {"avoid": ['
            + b",".join([b'{"position_world": {"x": 0, "y": 0, "z": 0}}'] * 65)
            + b"]}}",
            "options.avoid",
        ),
    ],
)
def test_malformed_json_is_422(server, body, words):
    reply = httpx.post(
        f"{http_url(server)}/v1/detect",
        content=body,
        headers={"Content-Type": "application/json"},
    )
    assert_error(reply, 422, "invalid_request", words)


def test_wrong_content_type_and_broken_multipart(server):
    base = f"{http_url(server)}/v1/detect"
    assert_error(
        httpx.post(base, content=b"x", headers={"Content-Type": "text/plain"}),
        422,
        "invalid_request",
        "Content-Type",
    )
    assert_error(httpx.post(base, files={"other": ("a", b"1")}), 422, "invalid_request", "scene")
    assert_error(
        httpx.post(base, files={"scene": ("scene.json", b"{oops")}), 400, "invalid_scene", "JSON"
    )


def test_oversize_payload(sample_scene, start_servers):
    servers = start_servers(max_request_mb=0.5, warmup=False)
    request = load_request(sample_scene)
    assert_error(post(servers, request), 413, "payload_too_large", "limit")
    with pytest.raises(ClientError) as refused:
        GraspdClient(grpc_url(servers)).detect(request)
    assert refused.value.kind == "payload_too_large"
    assert httpx.get(f"{http_url(servers)}/healthz").status_code == 200
