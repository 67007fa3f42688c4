"""Pick feedback and statistics through real servers: HTTP, gRPC, the client and the CLI; the
database survives a restart, eight clients at once lose no report, images are kept only when
the policy asks, an unusable data folder stops the start, and an unavailable database leaves
detection working while feedback answers 503."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest
from test_records import empty_database

from service.api.schemas import DetectOptions, DetectResponse
from service.client import ClientError, GraspdClient, load_request
from service.records.store import RecordStore
from service.serve.pick_records import local_database_url

pytestmark = pytest.mark.slow
BIN = Path(sys.executable).parent


def _url(servers) -> str:
    return f"http://127.0.0.1:{servers.http_port}"


def _detect(servers, sample_scene, top_k=3, **options) -> DetectResponse:
    request = load_request(sample_scene, DetectOptions(top_k=top_k, **options))
    with GraspdClient(_url(servers)) as client:
        return client.detect(request)


def _feedback(servers, **report) -> httpx.Response:
    return httpx.post(f"{_url(servers)}/v1/feedback", json=report, timeout=30)


def _stats(servers, **params) -> list[dict]:
    reply = httpx.get(f"{_url(servers)}/v1/stats", params=params, timeout=30)
    assert reply.status_code == 200, reply.text
    return reply.json()["rows"]


def test_feedback_over_http_grpc_and_the_cli_is_counted(start_servers, sample_scene):
    servers = start_servers(warmup=False)
    answer = _detect(servers, sample_scene)
    by_effector = {g.end_effector: g.rank for g in reversed(answer.grasps)}
    reply = _feedback(servers, request_id=answer.request_id, rank=by_effector["suction"],
                      outcome="picked", note="cycle 1")  # fmt: skip
    assert reply.status_code == 200, reply.text
    assert reply.json()["end_effector"] == "suction" and not reply.json()["replaced"]
    with GraspdClient(f"grpc://127.0.0.1:{servers.grpc_port}") as client:
        stored = client.feedback(answer.request_id, by_effector["gripper"], "dropped")
        assert (stored.end_effector, stored.scorer.scorer) == ("gripper", "hybrid")
        with pytest.raises(ClientError) as refused:
            client.feedback("no-such-request", 1, "picked")
        assert refused.value.kind == "unknown_request"
    cli = subprocess.run(
        [BIN / "graspd", "feedback", answer.request_id, str(by_effector["gripper"]), "missed",
         "--url", _url(servers)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert cli.returncode == 0 and "missed (replaced the earlier report)" in cli.stdout
    rows = {r["end_effector"]: r for r in _stats(servers)}
    assert rows["suction"]["picked"] == 1 and rows["suction"]["success_rate"] == 1.0
    assert rows["suction"]["model"] == "suction" and rows["suction"]["requests"] == 1
    assert rows["gripper"]["outcomes"] == {"missed": 1} and rows["gripper"]["attempts"] == 1
    assert rows["gripper"]["interval95"][0] == 0.0 and rows["suction"]["latency_ms"]["p50"] > 0
    rated = {
        g.end_effector: g.pick_rate.rate for g in answer.grasps if g.rank in by_effector.values()
    }
    check = rows["suction"]["pick_rate_check"]  # the shipped cards carry pick calibrations
    assert (check["attempts"], check["picked"], check["verdict"]) == (1, 1, "consistent")
    assert check["expected_rate"] == pytest.approx(rated["suction"], abs=1e-4)
    assert rows["gripper"]["pick_rate_check"]["picked"] == 0  # missed, replacing the drop
    metrics = httpx.get(f"{_url(servers)}/metrics").text
    assert 'graspd_picks_total{cell="",outcome="picked",scorer="suction"} 1.0' in metrics
    summary = httpx.get(f"{_url(servers)}/v1/requests/{answer.request_id}").json()
    assert [g["rank"] for g in summary["grasps"]] == [g.rank for g in answer.grasps]
    assert [g["pick_rate"] for g in summary["grasps"]] == [g.pick_rate.rate for g in answer.grasps]
    assert summary["dropped"]["suction"]["examined"] >= len(answer.grasps) // 2
    assert summary["images"] == [] and "--record-images" in summary["images_note"]


@pytest.mark.parametrize(
    ("report", "status", "kind", "words"),
    [
        ({"request_id": "unknown", "rank": 1, "outcome": "picked"}, 404, "unknown_request",
         ["'unknown'", "--retention-days"]),
        ({"rank": 1, "outcome": "picked"}, 422, "invalid_request", ["request_id"]),
        ({"request_id": "x", "rank": 0, "outcome": "picked"}, 422, "invalid_request", ["1"]),
        ({"request_id": "x", "rank": 1, "outcome": "lost"}, 422, "invalid_request", ["picked"]),
    ],
)  # fmt: skip
def test_bad_feedback_is_refused_clearly(server, report, status, kind, words):
    reply = _feedback(server, **report)
    assert reply.status_code == status, reply.text
    error = reply.json()["error"]
    assert error["kind"] == kind and all(w in error["message"] for w in words), error


def test_a_rank_not_returned_is_refused(server, sample_scene):
    answer = _detect(server, sample_scene, top_k=1, end_effectors=["suction"])
    reply = _feedback(server, request_id=answer.request_id, rank=7, outcome="picked")
    assert reply.status_code == 422 and "returned 1 grasp" in reply.json()["error"]["message"]


def test_the_records_survive_a_restart(start_servers, sample_scene, tmp_path):
    data = tmp_path / "records"
    first = start_servers(warmup=False, data_dir=data)
    answer = _detect(first, sample_scene, top_k=1, end_effectors=["suction"])
    assert _feedback(first, request_id=answer.request_id, rank=1, outcome="picked").is_success
    first.stop()
    second = start_servers(warmup=False, data_dir=data)
    (row,) = _stats(second)
    assert (row["requests"], row["picked"]) == (1, 1)
    reply = _feedback(second, request_id=answer.request_id, rank=1, outcome="collision")
    assert reply.json()["replaced"] is True


def test_eight_clients_reporting_at_once_lose_nothing(start_servers, sample_scene, tmp_path):
    data = tmp_path / "records"
    servers = start_servers(warmup=False, data_dir=data, workers=2)
    answers = [_detect(servers, sample_scene, top_k=4) for _ in range(3)]
    reports = [(a.request_id, g.rank) for a in answers for g in a.grasps]
    assert len(reports) >= 16

    def report(item):
        request_id, rank = item
        return _feedback(servers, request_id=request_id, rank=rank, outcome="picked").status_code

    with ThreadPoolExecutor(8) as pool:
        assert set(pool.map(report, reports)) == {200}
    store = RecordStore(local_database_url(data, 0))
    assert store.count("feedback") == len(reports)
    store.close()
    assert sum(r["reports"] for r in _stats(servers)) == len(reports)


def test_images_are_kept_only_when_the_policy_asks(start_servers, sample_scene):
    servers = start_servers(warmup=False, record_images=True)
    answer = _detect(servers, sample_scene, top_k=1)
    summary = httpx.get(f"{_url(servers)}/v1/requests/{answer.request_id}").json()
    assert summary["images"] == ["view.color.png", "view.depth.png"] and summary["scene"]["views"]
    picture = httpx.get(f"{_url(servers)}/console/requests/{answer.request_id}/picture.png")
    assert picture.status_code == 200 and picture.content.startswith(b"\x89PNG")


def test_a_cell_profile_caps_the_images_kept(start_servers, sample_scene, tmp_path):
    from service.core.cell import Recording, load_cell, write_cell

    cells = tmp_path / "cells"
    subprocess.run(
        [BIN / "graspd", "cell", "init", sample_scene, "--out", cells / "line-1.json"],
        check=True, capture_output=True,
    )  # fmt: skip
    profile = load_cell(cells / "line-1.json")
    recording = {"images": True, "max_image_mb": 0.01}
    write_cell(
        cells / "line-1.json", profile.model_copy(update={"recording": Recording(**recording)})
    )
    servers = start_servers(warmup=False, cells=cells)
    request = load_request(sample_scene, DetectOptions(top_k=1), cell="line-1")
    with GraspdClient(_url(servers)) as client:
        answer = client.detect(request)
    summary = httpx.get(f"{_url(servers)}/v1/requests/{answer.request_id}").json()
    assert summary["cell"] == "line-1" and summary["images"] == []
    assert "over recording.max_image_mb 0.01" in summary["images_note"]


def test_an_unusable_data_folder_stops_the_start(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    for flags, words in [
        (["--data-dir", str(blocker / "records")], "cannot write there"),
        (["--data-dir", str(tmp_path / "ok"), "--min-free-disk-mb", "1e15"], "MB free"),
    ]:
        done = subprocess.run(
            [BIN / "graspd", "serve", "--http-port", "0", "--grpc-port", "0", *flags],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert done.returncode == 1, done.stderr
        assert "error: --data-dir" in done.stderr and words in done.stderr, done.stderr
        assert "Traceback" not in done.stderr


def test_detection_goes_on_without_the_database(start_servers, sample_scene, tmp_path, caplog):
    missing = tmp_path / "no-such-folder" / "records.db"
    with caplog.at_level(logging.ERROR, logger="graspd.records"):
        servers = start_servers(warmup=False, database_url=f"sqlite:///{missing}")
    assert any("unavailable" in r.getMessage() for r in caplog.records)
    answer = _detect(servers, sample_scene, top_k=1, end_effectors=["suction"])
    assert answer.grasps
    reply = _feedback(servers, request_id=answer.request_id, rank=1, outcome="picked")
    assert reply.status_code == 503, reply.text
    error = reply.json()["error"]
    assert error["kind"] == "storage_unavailable" and "records.db" in error["message"]
    assert httpx.get(f"{_url(servers)}/v1/stats").status_code == 503
    page = httpx.get(f"{_url(servers)}/console")
    assert page.status_code == 503 and "Pick records unavailable" in page.text


@pytest.mark.parametrize("shared", ["data_dir", "GRASPD_TEST_DATABASE_URL"])
def test_two_replicas_share_one_database(start_servers, sample_scene, tmp_path, shared):
    """A request answered by one replica gets its feedback through the other (several
    replicas against one database: one SQLite file on one machine, or e.g. PostgreSQL)."""
    if shared == "data_dir":
        where = {"data_dir": tmp_path / "records"}
    else:
        url = os.environ.get("GRASPD_TEST_DATABASE_URL")
        if url is None:
            pytest.skip("GRASPD_TEST_DATABASE_URL not set (a database to run this on too)")
        where = {"database_url": empty_database(url)}
    first, second = (start_servers(warmup=False, **where) for _ in range(2))
    answer = _detect(first, sample_scene, top_k=1, end_effectors=["suction"])
    reply = _feedback(second, request_id=answer.request_id, rank=1, outcome="picked")
    assert reply.status_code == 200, reply.text
    (row,) = _stats(first)
    assert (row["requests"], row["picked"]) == (1, 1)
