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
from sqlalchemy import MetaData, create_engine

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
from service.records.stats import (
    LATENCY_STEP,
    StatsInput,
    latency_bucket,
    pick_rate_check,
    pick_stats,
)
from service.records.store import PendingRecord, RecordStore
from service.records.summary import RecordedGrasp, RequestSummary
from service.serve.pick_records import StorageStartupError, local_database_url

IDENTITY = Pose(position=Vector3(x=0, y=0, z=0), orientation=Quaternion(x=0, y=0, z=0, w=1))
SUCTION = ScorerInfo(scorer="model", model="suction", version="6ecfd815bd1d")
GRIPPER = ScorerInfo(scorer="baseline")


def _summary(
    request_id: str, cell: str = "", effectors=("suction", "gripper"), at=None, rates=None
):
    grasps = [
        RecordedGrasp(
            rank=i + 1,
            score=0.9 - 0.1 * i,
            end_effector=e,
            pose_bin=IDENTITY,
            contact_bin=Vector3(x=0, y=0, z=0.05),
            pick_rate=None if rates is None else rates[i],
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
    found = MetaData()
    found.reflect(engine)
    found.drop_all(engine)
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
    suction = next(r for r in store.stats(0).rows if r.end_effector == "suction")
    assert suction.outcomes == {"picked": 1} and suction.requests == 1  # the drop uncounted
    with pytest.raises(UnknownRequestError, match="'nope'"):
        store.add_feedback(FeedbackRequest(request_id="nope", rank=1, outcome="picked"))
    with pytest.raises(RequestError, match="rank: 3, but request 'r1' returned 2 grasp"):
        store.add_feedback(FeedbackRequest(request_id="r1", rank=3, outcome="picked"))


def test_attempts_at_rated_grasps_are_read_against_their_pick_rates(store):
    """Attempts at grasps with a pick rate count with it, a replaced report is taken back, and
    grasps without a rate and reports that were no attempt are not counted."""
    for i in range(4):
        summary = _summary(f"r{i}", "line-3", ("suction", "suction"), rates=[0.9, None])
        store.add_request(_record(summary))
    for i, outcome in enumerate(["picked", "dropped", "missed", "not_attempted"]):
        store.add_feedback(FeedbackRequest(request_id=f"r{i}", rank=1, outcome=outcome))
        store.add_feedback(FeedbackRequest(request_id=f"r{i}", rank=2, outcome="picked"))
    store.add_feedback(FeedbackRequest(request_id="r2", rank=1, outcome="picked"))  # replaces
    row = next(r for r in store.stats(0).rows if r.end_effector == "suction")
    assert (row.attempts, row.picked) == (7, 6)
    check = row.pick_rate_check
    assert (check.attempts, check.picked) == (3, 2)
    assert check.expected_rate == pytest.approx(0.9) and check.verdict == "consistent"
    store.add_request(_record(_summary("plain", "line-4", ("gripper",))))
    store.add_feedback(FeedbackRequest(request_id="plain", rank=1, outcome="picked"))
    assert {r.pick_rate_check for r in store.stats(0, "line-4").rows} == {None}


def test_a_database_of_the_first_schema_is_upgraded_with_its_counts(tmp_path):
    """A database made by migration 0001, with statistics in it, opens at the latest schema:
    the old hours count, with no rated attempts."""
    from alembic import command
    from alembic.config import Config

    from service.records.store import MIGRATIONS

    url = local_database_url(tmp_path / "records", 0)
    engine = create_engine(url)
    config = Config()
    config.set_main_option("script_location", MIGRATIONS)
    with engine.begin() as connection:
        config.attributes["connection"] = connection
        command.upgrade(config, "0001")
        connection.exec_driver_sql(
            "INSERT INTO hourly_stats (hour, cell, end_effector, scorer, model, version, "
            "requests, picked, dropped, missed, collision, not_attempted) "
            "VALUES (1, 'old', 'suction', 'model', 'suction', 'v0', 3, 2, 1, 0, 0, 0)"
        )
    engine.dispose()
    store = RecordStore(url)
    (row,) = store.stats(0).rows
    assert (row.requests, row.attempts, row.picked, row.pick_rate_check) == (3, 3, 2, None)
    store.close()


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
    assert store.purge(now, 9 * 86_400, 365 * 86_400) == (1, 2)  # "old" and two scenes gone
    assert store.summary("old") is None and store.summary("week") is not None
    assert store.cloud("week") is None and store.images("week") == {}
    assert not store.scene_kept("week") and store.scene_kept("new")
    assert store.cloud("new") == b"points" and store.images("new") == {"view.color.png": b"kept"}
    assert store.count("request_images") == 1 and store.count("feedback") == 0
    assert store.cells() == {"": "new"}  # the latest request of each cell with statistics
    with pytest.raises(UnknownRequestError):
        store.add_feedback(FeedbackRequest(request_id="old", rank=2, outcome="picked"))
    suction = next(r for r in store.stats(0).rows if r.end_effector == "suction")
    assert (suction.requests, suction.picked) == (3, 1)  # the statistics outlive the requests
    store.purge(now, 9 * 86_400, 9.5 * 86_400)
    suction = next(r for r in store.stats(0).rows if r.end_effector == "suction")
    assert (suction.requests, suction.picked) == (2, 1)  # ... until their own retention
    assert [r.requests for r in store.stats(now - 3600).rows] == [1, 1]  # the last hour's


def test_the_statistics_count_attempts_with_their_interval():
    reported = ("a", "suction", "model", "suction", "v1")
    measured = ("a", "suction", "model", "suction", SUCTION.version)
    b = latency_bucket
    counts = StatsInput(
        requests={measured: 4},
        latency={measured: {b(100): 1, b(200): 2, b(400): 1}},
        outcomes={reported: {"picked": 7, "dropped": 1, "collision": 1, "not_attempted": 1}},
    )
    with_requests, with_reports = pick_stats(counts)  # sorted: "6ecf..." < "v1"
    assert (with_reports.reports, with_reports.attempts, with_reports.picked) == (10, 9, 7)
    assert with_reports.success_rate == pytest.approx(7 / 9)
    assert with_reports.interval95 == pytest.approx(wilson(7, 9))
    assert with_reports.requests == 0 and with_reports.latency_ms is None  # another version
    assert (with_requests.success_rate, with_requests.interval95) == (None, None)
    p = with_requests.latency_ms  # nearest rank, the upper edge of its bucket: never lower
    assert 200 <= p.p50 <= 200 * LATENCY_STEP and 400 <= p.p95 == p.p99 <= 400 * LATENCY_STEP
    assert pick_stats(StatsInput()) == []


@pytest.mark.parametrize(
    ("picked", "expected", "verdict"),
    [(12, 0.9, "below"), (26, 0.9, "consistent"), (30, 0.6, "above")],
)
def test_a_pick_rate_check_says_where_the_cell_stands(picked, expected, verdict):
    check = pick_rate_check(30, picked, 30 * expected)
    assert check.verdict == verdict and check.interval95 == pytest.approx(wilson(picked, 30))
    assert check.expected_rate == pytest.approx(expected)


def test_an_unusable_data_folder_is_refused_at_start_up(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    with pytest.raises(StorageStartupError, match=r"--data-dir .*a-file/records: cannot write"):
        local_database_url(blocker / "records", 0)
    with pytest.raises(StorageStartupError, match="MB free, under --min-free-disk-mb 1e"):
        local_database_url(tmp_path / "records", 1e15)
