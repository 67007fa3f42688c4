"""The pick-record database on its own: the migrations make the tables' schema, requests and
feedback round-trip, a report replaces the earlier one of its grasp, unknown requests and
ranks are refused, records survive reopening, retention deletes requests but keeps the
statistics, and the statistics count attempts with their Wilson interval."""

from __future__ import annotations

import os
import time

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine

from service.api.schemas import (
    BinInfo,
    FeedbackRequest,
    Pose,
    Quaternion,
    ScorerInfo,
    Vector3,
)
from service.core.errors import RequestError, UnknownRequestError
from service.core.proportion import wilson
from service.records import tables
from service.records.stats import StatsInput, pick_stats
from service.records.store import PendingRecord, RecordStore
from service.records.summary import RecordedGrasp, RequestSummary
from service.serve.pick_records import StorageStartupError, local_database_url

IDENTITY = Pose(position=Vector3(x=0, y=0, z=0), orientation=Quaternion(x=0, y=0, z=0, w=1))
SUCTION = ScorerInfo(scorer="model", model="suction", version="6ecfd815bd1d")
GRIPPER = ScorerInfo(scorer="baseline")


def _summary(request_id: str, cell: str = "", effectors=("suction", "gripper"), at=None):
    grasps = [
        RecordedGrasp(
            rank=i + 1,
            score=0.9 - 0.1 * i,
            end_effector=e,
            pose_bin=IDENTITY,
            contact_bin=Vector3(x=0, y=0, z=0.05),
        )
        for i, e in enumerate(effectors)
    ]
    return RequestSummary(
        request_id=request_id,
        cell=cell,
        created_at=time.time() if at is None else at,
        interface="http",
        latency_ms=100.0 + len(request_id),
        grasps=grasps,
        bin=BinInfo(pose_world=IDENTITY, size_m=[0.6, 0.4, 0.2], localized=True),
        bin_size_m=(0.6, 0.4, 0.2),
        T_world_bin=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
        timings_ms={"total": 100.0},
        scorers={"suction": SUCTION, "gripper": GRIPPER},
        warnings=[],
        dropped={"suction": {"examined": 64, "seal": 10, "spacing": 3}},
    )


def _record(summary: RequestSummary, scene_days: float = 7) -> PendingRecord:
    images = {"view.color.png": b"kept"}
    return PendingRecord(summary, b"points", images, summary.created_at + scene_days * 86_400)


DATABASE_URL = os.environ.get("GRASPD_TEST_DATABASE_URL")
"""Another database to run these tests on as well (e.g. postgresql+psycopg://...); it is
emptied first."""


def empty_database(url: str) -> str:
    """`url` with no graspd table in it (the migrations then run from the start)."""
    engine = create_engine(url)
    tables.metadata.drop_all(engine)
    with engine.begin() as db:
        db.exec_driver_sql("DROP TABLE IF EXISTS alembic_version")
    engine.dispose()
    return url


@pytest.fixture(params=["sqlite", "GRASPD_TEST_DATABASE_URL"])
def database_url(request, tmp_path):
    if request.param == "sqlite":
        return local_database_url(tmp_path / "records", 0)
    if DATABASE_URL is None:
        pytest.skip("GRASPD_TEST_DATABASE_URL not set (a database to run these tests on too)")
    return empty_database(DATABASE_URL)


@pytest.fixture()
def store(database_url):
    opened = RecordStore(database_url)
    yield opened
    opened.close()


def test_the_migrations_make_the_tables_schema(store):
    with store.engine.connect() as db:
        assert compare_metadata(MigrationContext.configure(db), tables.metadata) == []
    if store.url.startswith("sqlite"):
        with store.engine.connect() as db:
            assert db.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"


def test_feedback_round_trip_replacement_and_refusals(store):
    store.add_request(_record(_summary("r1", "line-3")))
    first = store.add_feedback(FeedbackRequest(request_id="r1", rank=1, outcome="dropped"))
    assert (first.end_effector, first.cell, first.replaced, first.scorer) == (
        "suction",
        "line-3",
        False,
        SUCTION,
    )
    again = store.add_feedback(FeedbackRequest(request_id="r1", rank=1, outcome="picked"))
    assert again.replaced and store.count("feedback") == 1
    assert store.reports("r1") == {1: "picked"}
    with pytest.raises(UnknownRequestError, match="'nope'"):
        store.add_feedback(FeedbackRequest(request_id="nope", rank=1, outcome="picked"))
    with pytest.raises(RequestError, match="rank: 3, but request 'r1' returned 2 grasp"):
        store.add_feedback(FeedbackRequest(request_id="r1", rank=3, outcome="picked"))


def test_records_survive_reopening(database_url):
    url = database_url
    first = RecordStore(url)
    first.add_request(_record(_summary("r1")))
    first.add_feedback(FeedbackRequest(request_id="r1", rank=2, outcome="missed", note="plc 7"))
    first.close()
    reopened = RecordStore(url)  # the migrations run again and change nothing
    assert reopened.summary("r1").grasps[1].end_effector == "gripper"
    (row,) = [r for r in reopened.stats(0).rows if r.reports]
    assert (row.end_effector, row.outcomes, row.attempts, row.picked) == (
        "gripper",
        {"missed": 1},
        1,
        0,
    )
    reopened.close()


def test_retention_deletes_requests_and_scenes_and_keeps_the_statistics(store):
    now = time.time()
    store.add_request(_record(_summary("old", at=now - 10 * 86_400)))
    store.add_request(_record(_summary("week", at=now - 8 * 86_400), scene_days=7))
    store.add_request(_record(_summary("new", at=now)))
    store.add_feedback(FeedbackRequest(request_id="old", rank=1, outcome="picked"), now=now)
    assert store.purge(now, 9 * 86_400) == (1, 2)  # "old" gone; its and "week"'s scenes too
    assert store.summary("old") is None and store.summary("week") is not None
    assert store.cloud("week") is None and store.images("week") == {}
    assert store.cloud("new") == b"points" and store.images("new") == {"view.color.png": b"kept"}
    assert store.count("request_images") == 1
    with pytest.raises(UnknownRequestError):
        store.add_feedback(FeedbackRequest(request_id="old", rank=2, outcome="picked"))
    suction = next(r for r in store.stats(now - 86_400).rows if r.end_effector == "suction")
    assert (suction.requests, suction.picked) == (1, 1)  # the report outlives its request


def test_the_statistics_count_attempts_with_their_interval():
    reports = [
        ("a", "suction", "model", "suction", "v1", outcome, 0.0)
        for outcome in ["picked"] * 7 + ["dropped", "collision", "not_attempted"]
    ]
    requests = [("a", 100.0 * (i + 1), {"suction": SUCTION}) for i in range(4)]
    rows = pick_stats(StatsInput(requests, reports))
    with_reports = next(r for r in rows if r.reports)
    assert (with_reports.reports, with_reports.attempts, with_reports.picked) == (10, 9, 7)
    assert with_reports.success_rate == pytest.approx(7 / 9)
    assert with_reports.interval95 == pytest.approx(wilson(7, 9))
    assert with_reports.requests == 0  # its requests ran another version
    measured = next(r for r in rows if r.requests)
    assert (measured.success_rate, measured.interval95) == (None, None)
    assert measured.latency_ms.p50 == pytest.approx(250.0)
    assert pick_stats(StatsInput([], [])) == []


def test_an_unusable_data_folder_is_refused_at_start_up(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    with pytest.raises(StorageStartupError, match=r"--data-dir .*a-file/records: cannot write"):
        local_database_url(blocker / "records", 0)
    with pytest.raises(StorageStartupError, match="MB free, under --min-free-disk-mb 1e"):
        local_database_url(tmp_path / "records", 1e15)
