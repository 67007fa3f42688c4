"""The pick-record database: requests, their kept images and feedback written and read over
SQLAlchemy (SQLite in WAL mode by default, any URL it knows, e.g. PostgreSQL for several
replicas), its schema brought up to date by Alembic when it is opened."""

from __future__ import annotations

import time
from dataclasses import dataclass

from alembic import command
from alembic.config import Config
from sqlalchemy import create_engine, delete, event, func, insert, select, update
from sqlalchemy.engine import Engine
from sqlalchemy.exc import IntegrityError, SQLAlchemyError

from service.api.schemas import ATTEMPTED, FeedbackRequest, FeedbackResponse, Stats
from service.core.errors import RequestError, UnknownRequestError
from service.records import tables
from service.records.stats import StatsInput, pick_stats
from service.records.summary import RequestSummary

SQLITE_BUSY_TIMEOUT_MS = 10_000
"""How long a SQLite writer waits for another's lock before failing: feedback from many clients
at once queues for the one writer rather than failing."""
MIGRATIONS = "service.records:migrations"
MIGRATION_TRIES = 3
MIGRATION_RETRY_S = 1.0
"""Replicas starting together may race to migrate: the losers wait this long and try again."""
"""Where Alembic's scripts are (a package resource, so an installed wheel carries them)."""


@dataclass(frozen=True)
class PendingRecord:
    """One answered request to be written."""

    summary: RequestSummary
    cloud: bytes
    images: dict[str, bytes]
    scene_expires_at: float
    """When its cloud and images are deleted (unix seconds)."""


@dataclass(frozen=True)
class CellActivity:
    """A cell's latest request and how many are recorded."""

    cell: str
    requests: int
    last_at: float
    last_request_id: str


class RecordStore:
    """The database behind `url`, migrated to the latest schema on opening."""

    def __init__(self, url: str) -> None:
        self.url = url
        sqlite = url.startswith("sqlite")
        self.engine: Engine = create_engine(
            url,
            connect_args={"check_same_thread": False} if sqlite else {},
            pool_pre_ping=not sqlite,
        )
        if sqlite:
            event.listen(self.engine, "connect", _sqlite_pragmas)
        self._migrate()

    def _migrate(self) -> None:
        """Upgrade to the latest schema; tried again when another replica starting at the
        same moment migrated first (its DDL then fails here and rolls back)."""
        config = Config()
        config.set_main_option("script_location", MIGRATIONS)
        for attempt in range(MIGRATION_TRIES):
            try:
                with self.engine.begin() as connection:
                    config.attributes["connection"] = connection
                    command.upgrade(config, "head")
                return
            except SQLAlchemyError:
                if attempt == MIGRATION_TRIES - 1:
                    raise
                time.sleep(MIGRATION_RETRY_S)

    def close(self) -> None:
        self.engine.dispose()

    def add_request(self, record: PendingRecord) -> None:
        s = record.summary
        with self.engine.begin() as db:
            pk = db.execute(
                insert(tables.requests).values(
                    request_id=s.request_id,
                    cell=s.cell,
                    created_at=s.created_at,
                    interface=s.interface,
                    latency_ms=s.latency_ms,
                    summary=s.model_dump_json(),
                    cloud=record.cloud,
                    scene_expires_at=record.scene_expires_at,
                )
            ).inserted_primary_key[0]
            if record.images:
                db.execute(
                    insert(tables.request_images),
                    [{"request_pk": pk, "name": n, "data": d} for n, d in record.images.items()],
                )

    def _latest(self, db, request_id: str):
        return db.execute(
            select(tables.requests.c.id, tables.requests.c.summary)
            .where(tables.requests.c.request_id == request_id)
            .order_by(tables.requests.c.id.desc())
            .limit(1)
        ).first()

    def summary(self, request_id: str) -> RequestSummary | None:
        """The latest request recorded under `request_id`."""
        with self.engine.connect() as db:
            row = self._latest(db, request_id)
        return None if row is None else RequestSummary.model_validate_json(row.summary)

    def cloud(self, request_id: str) -> bytes | None:
        with self.engine.connect() as db:
            return db.execute(
                select(tables.requests.c.cloud)
                .where(tables.requests.c.request_id == request_id)
                .order_by(tables.requests.c.id.desc())
                .limit(1)
            ).scalar()

    def images(self, request_id: str) -> dict[str, bytes]:
        """The latest such request's kept image files by name (none: {})."""
        with self.engine.connect() as db:
            row = self._latest(db, request_id)
            if row is None:
                return {}
            found = db.execute(
                select(tables.request_images.c.name, tables.request_images.c.data).where(
                    tables.request_images.c.request_pk == row.id
                )
            )
            return {name: bytes(data) for name, data in found}

    def add_feedback(self, report: FeedbackRequest, now: float | None = None) -> FeedbackResponse:
        """Store a report of one grasp (a second report of the same grasp replaces the first);
        UnknownRequestError for a request not recorded, RequestError for a rank it did not
        return."""
        now = time.time() if now is None else now
        with self.engine.begin() as db:
            row = self._latest(db, report.request_id)
            if row is None:
                raise UnknownRequestError(
                    f"request_id {report.request_id!r}: no answered request of that id is "
                    "recorded here (never answered by this server's database, or older than "
                    "--retention-days)"
                )
            summary = RequestSummary.model_validate_json(row.summary)
            grasp = next((g for g in summary.grasps if g.rank == report.rank), None)
            if grasp is None:
                raise RequestError(
                    f"rank: {report.rank}, but request {report.request_id!r} returned "
                    f"{len(summary.grasps)} grasp(s)"
                )
            scorer = summary.scorers[grasp.end_effector]
            values = {
                "request_id": report.request_id,
                "outcome": report.outcome,
                "note": report.note,
                "created_at": now,
                "cell": summary.cell,
                "end_effector": grasp.end_effector,
                "scorer": scorer.scorer,
                "model": scorer.model,
                "version": scorer.version,
            }
            replaced = self._upsert_feedback(db, row.id, report.rank, values)
        return FeedbackResponse(
            request_id=report.request_id,
            rank=report.rank,
            outcome=report.outcome,
            end_effector=grasp.end_effector,
            cell=summary.cell,
            replaced=replaced,
            scorer=scorer,
        )

    def _upsert_feedback(self, db, request_pk: int, rank: int, values: dict) -> bool:
        """Update this grasp's report or insert it; True when one was there."""
        table = tables.feedback
        same = (table.c.request_pk == request_pk) & (table.c.rank == rank)
        if db.execute(update(table).where(same).values(**values)).rowcount:
            return True
        try:
            with db.begin_nested():
                db.execute(insert(table).values(request_pk=request_pk, rank=rank, **values))
        except IntegrityError:  # another report of this grasp came in between
            db.execute(update(table).where(same).values(**values))
            return True
        return False

    def reports(self, request_id: str) -> dict[int, str]:
        """Rank -> outcome reported, for the latest request of that id."""
        f = tables.feedback.c
        with self.engine.connect() as db:
            row = self._latest(db, request_id)
            if row is None:
                return {}
            found = db.execute(select(f.rank, f.outcome).where(f.request_pk == row.id))
            return dict(found.all())

    def recent(self, cell: str | None = None, limit: int = 50) -> list[RequestSummary]:
        """The latest requests, newest first (of one cell when given)."""
        query = select(tables.requests.c.summary).order_by(tables.requests.c.id.desc())
        if cell is not None:
            query = query.where(tables.requests.c.cell == cell)
        with self.engine.connect() as db:
            rows = db.execute(query.limit(limit)).scalars()
            return [RequestSummary.model_validate_json(s) for s in rows]

    def cells(self) -> list[CellActivity]:
        """Every cell with a recorded request, most recently active first."""
        r = tables.requests.c
        latest = (
            select(r.cell, func.count().label("n"), func.max(r.id).label("last_pk"))
            .group_by(r.cell)
            .subquery()
        )
        query = (
            select(latest.c.cell, latest.c.n, r.created_at, r.request_id)
            .join(tables.requests, r.id == latest.c.last_pk)
            .order_by(r.created_at.desc())
        )
        with self.engine.connect() as db:
            return [CellActivity(*row) for row in db.execute(query)]

    def stats(self, since: float, cell: str | None = None) -> Stats:
        """Pick statistics of the requests and reports since `since` (unix seconds)."""
        r, f = tables.requests.c, tables.feedback.c
        requests = select(r.cell, r.latency_ms, r.summary).where(r.created_at >= since)
        reports = select(
            f.cell, f.end_effector, f.scorer, f.model, f.version, f.outcome, f.created_at
        ).where(f.created_at >= since)
        if cell is not None:
            requests, reports = requests.where(r.cell == cell), reports.where(f.cell == cell)
        with self.engine.connect() as db:
            rows = StatsInput(
                requests=[
                    (c, ms, RequestSummary.model_validate_json(s).scorers)
                    for c, ms, s in db.execute(requests)
                ],
                reports=[tuple(row) for row in db.execute(reports)],
            )
        return Stats(since=since, rows=pick_stats(rows))

    def outcomes_over_time(self, cell: str, since: float) -> list[tuple[float, str]]:
        """(time, outcome) of every attempt reported for `cell` since `since`, oldest first."""
        f = tables.feedback.c
        query = (
            select(f.created_at, f.outcome)
            .where((f.cell == cell) & (f.created_at >= since) & f.outcome.in_(ATTEMPTED))
            .order_by(f.created_at)
        )
        with self.engine.connect() as db:
            return [tuple(row) for row in db.execute(query)]

    def count(self, table: str) -> int:
        """Rows of one table (for operators and tests)."""
        with self.engine.connect() as db:
            return db.execute(
                select(func.count()).select_from(tables.metadata.tables[table])
            ).scalar()

    def purge(self, now: float, retention_s: float) -> tuple[int, int]:
        """Delete requests older than `retention_s`, and the clouds and images of those past
        their scene retention; the (requests, scenes) deleted. Reports stay: the statistics
        keep them."""
        r, f = tables.requests.c, tables.feedback.c
        with self.engine.begin() as db:
            old = select(r.id).where(r.created_at < now - retention_s)
            expired = select(r.id).where(r.scene_expires_at < now)
            db.execute(
                delete(tables.request_images).where(tables.request_images.c.request_pk.in_(expired))
            )
            scenes = db.execute(
                update(tables.requests)
                .where(r.scene_expires_at < now)
                .values(cloud=None, scene_expires_at=None)
            ).rowcount
            db.execute(update(tables.feedback).where(f.request_pk.in_(old)).values(request_pk=None))
            db.execute(
                delete(tables.request_images).where(tables.request_images.c.request_pk.in_(old))
            )
            requests = db.execute(
                delete(tables.requests).where(r.created_at < now - retention_s)
            ).rowcount
        return requests, scenes


def _sqlite_pragmas(connection, _record) -> None:
    """WAL (readers never wait for the writer), a busy timeout, foreign keys on."""
    cursor = connection.cursor()
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
    cursor.execute("PRAGMA foreign_keys=ON")
    cursor.close()
