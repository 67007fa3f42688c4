"""The pick-record database: requests, their kept images and feedback written and read over
SQLAlchemy (SQLite in WAL mode by default, any URL it knows, e.g. PostgreSQL for several
replicas), its schema brought up to date by Alembic when it is opened."""

from __future__ import annotations

import time
from dataclasses import dataclass

from alembic import command
from alembic.config import Config
from sqlalchemy import and_, create_engine, delete, event, func, insert, select, update
from sqlalchemy.engine import Engine
from sqlalchemy.exc import IntegrityError, SQLAlchemyError

from service.api.schemas import ATTEMPTED, FeedbackRequest, FeedbackResponse, Stats
from service.core.errors import RequestError, UnknownRequestError
from service.records import tables
from service.records.stats import StatsInput, latency_bucket, pick_stats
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
            hour = _hour(s.created_at)
            for effector, info in s.scorers.items():
                scorer = info.model_dump(include={"scorer", "model", "version"})
                key = {"hour": hour, "cell": s.cell, "end_effector": effector, **scorer}
                _count(db, tables.hourly_stats, key, {"requests": 1})
                bucket = {"bucket": latency_bucket(s.latency_ms)}
                _count(db, tables.hourly_latency, key | bucket, {"requests": 1})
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
        """The latest such request's scored points (summary.encode_cloud); None past its
        scene retention."""
        return self._latest_column(request_id, tables.requests.c.cloud)

    def scene_kept(self, request_id: str) -> bool:
        """Whether the latest such request's points (and kept images) are still there, without
        reading them."""
        return bool(self._latest_column(request_id, tables.requests.c.cloud.is_not(None)))

    def _latest_column(self, request_id: str, column):
        with self.engine.connect() as db:
            return db.execute(
                select(column)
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
            replaced = self._upsert_feedback(db, row.id, report.rank, values, grasp.pick_rate)
        return FeedbackResponse(
            request_id=report.request_id,
            rank=report.rank,
            outcome=report.outcome,
            end_effector=grasp.end_effector,
            cell=summary.cell,
            replaced=replaced,
            scorer=scorer,
        )

    def _upsert_feedback(
        self, db, request_pk: int, rank: int, values: dict, pick_rate: float | None
    ) -> bool:
        """Store this grasp's report, replacing an earlier one, and count it in its hour (the
        earlier one uncounted), with the grasp's `pick_rate` where it had one; True when one
        was there."""
        table = tables.feedback
        same = (table.c.request_pk == request_pk) & (table.c.rank == rank)
        key = {k: values[k] for k in tables.STATS_KEY}
        earlier = db.execute(
            select(table.c.outcome, table.c.created_at).where(same).with_for_update()
        ).first()
        if earlier is None:
            try:
                with db.begin_nested():
                    db.execute(insert(table).values(request_pk=request_pk, rank=rank, **values))
            except IntegrityError:  # another report of this grasp came in between
                earlier = db.execute(
                    select(table.c.outcome, table.c.created_at).where(same).with_for_update()
                ).first()
        if earlier is not None:
            db.execute(update(table).where(same).values(**values))
            before = key | {"hour": _hour(earlier.created_at)}
            _count(db, tables.hourly_stats, before, _counted(earlier.outcome, pick_rate, -1))
        now = key | {"hour": _hour(values["created_at"])}
        _count(db, tables.hourly_stats, now, _counted(values["outcome"], pick_rate, 1))
        return earlier is not None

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

    def cells(self) -> dict[str, str | None]:
        """Every cell with statistics -> the id of its latest recorded request (None when its
        requests are past their retention): an index look-up each, whatever their number."""
        r = tables.requests.c
        with self.engine.connect() as db:
            names = db.execute(select(tables.hourly_stats.c.cell).distinct()).scalars().all()
            return {
                name: db.execute(
                    select(r.request_id)
                    .where(r.cell == name)
                    .order_by(r.created_at.desc(), r.id.desc())
                    .limit(1)
                ).scalar()
                for name in names
            }

    def stats(self, since: float, cell: str | None = None) -> Stats:
        """Pick statistics of the hours from the one holding `since` (unix seconds) on."""
        hourly, latency = tables.hourly_stats.c, tables.hourly_latency.c
        key = [hourly[k] for k in tables.STATS_KEY]
        latency_key = [latency[k] for k in tables.STATS_KEY]
        in_stats, in_latency = hourly.hour >= _hour(since), latency.hour >= _hour(since)
        if cell is not None:
            in_stats, in_latency = (
                in_stats & (hourly.cell == cell),
                in_latency & (latency.cell == cell),
            )
        outcomes_at = 6 + len(tables.OUTCOME_COLUMNS)
        sums = [
            func.sum(hourly.requests),
            *(func.sum(hourly[o]) for o in tables.OUTCOME_COLUMNS),
            *(func.sum(hourly[name]) for name, _, _ in tables.RATED_COLUMNS),
        ]
        counts = StatsInput()
        with self.engine.connect() as db:
            for row in db.execute(select(*key, *sums).where(in_stats).group_by(*key)):
                k = tuple(row[:5])
                counts.requests[k] = int(row[5])
                outcomes = zip(tables.OUTCOME_COLUMNS, row[6:outcomes_at], strict=True)
                counts.outcomes[k] = {o: int(n) for o, n in outcomes if n}
                attempts, picked, expected = row[outcomes_at:]
                if attempts:
                    counts.rated[k] = (int(attempts), int(picked), float(expected))
            for *k, bucket, n in db.execute(
                select(*latency_key, latency.bucket, func.sum(latency.requests))
                .where(in_latency)
                .group_by(*latency_key, latency.bucket)
            ):
                counts.latency.setdefault(tuple(k), {})[int(bucket)] = int(n)
        return Stats(since=_hour(since) * 3600.0, rows=pick_stats(counts))

    def attempts_by_hour(self, cell: str, since: float) -> list[tuple[float, int, int]]:
        """(hour's start in unix seconds, attempts, picked) of `cell`'s hours with reports,
        from the one holding `since` on, oldest first."""
        hourly = tables.hourly_stats.c
        attempts = sum(func.sum(hourly[o]) for o in ATTEMPTED)
        query = (
            select(hourly.hour, attempts, func.sum(hourly.picked))
            .where((hourly.cell == cell) & (hourly.hour >= _hour(since)))
            .group_by(hourly.hour)
            .order_by(hourly.hour)
        )
        with self.engine.connect() as db:
            return [(h * 3600.0, int(n), int(k)) for h, n, k in db.execute(query) if n]

    def count(self, table: str) -> int:
        """Rows of one table (for operators and tests)."""
        with self.engine.connect() as db:
            return db.execute(
                select(func.count()).select_from(tables.metadata.tables[table])
            ).scalar()

    def purge(self, now: float, retention_s: float, stats_retention_s: float) -> tuple[int, int]:
        """Delete requests older than `retention_s` (with their reports and images), the
        clouds and images of those past their scene retention, and the hourly statistics older
        than `stats_retention_s`; the (requests, scenes) deleted."""
        r, f, i = tables.requests.c, tables.feedback.c, tables.request_images.c
        with self.engine.begin() as db:
            old = select(r.id).where(r.created_at < now - retention_s)
            expired = select(r.id).where(r.scene_expires_at < now)
            db.execute(delete(tables.request_images).where(i.request_pk.in_(expired)))
            scenes = db.execute(
                update(tables.requests)
                .where(r.scene_expires_at < now)
                .values(cloud=None, scene_expires_at=None)
            ).rowcount
            db.execute(delete(tables.feedback).where(f.request_pk.in_(old)))
            db.execute(delete(tables.request_images).where(i.request_pk.in_(old)))
            requests = db.execute(
                delete(tables.requests).where(r.created_at < now - retention_s)
            ).rowcount
            first_hour = _hour(now - stats_retention_s)
            for table in (tables.hourly_stats, tables.hourly_latency):
                db.execute(delete(table).where(table.c.hour < first_hour))
        return requests, scenes


def _hour(t: float) -> int:
    """The hour holding unix time `t` (unix seconds // 3600)."""
    return int(t // 3600)


def _counted(outcome: str, pick_rate: float | None, sign: int) -> dict[str, float]:
    """The hourly counts one report adds (sign 1) or takes back (-1): its outcome, and for an
    attempt at a grasp with a pick rate, the rated attempt, its pick and the expected pick."""
    counts: dict[str, float] = {outcome: sign}
    if pick_rate is not None and outcome in ATTEMPTED:
        counts |= {
            "rated_attempts": sign,
            "rated_picked": sign * (outcome == "picked"),
            "expected_picks": sign * pick_rate,
        }
    return counts


def _count(db, table, key: dict, increments: dict[str, float]) -> None:
    """Add `increments` to the counts of `table`'s row of `key`, made (zeros) if missing;
    another writer making it at the same moment is waited for, not overwritten."""
    same = and_(*(table.c[k] == v for k, v in key.items()))
    add = {c: table.c[c] + n for c, n in increments.items()}
    if db.execute(update(table).where(same).values(**add)).rowcount:
        return
    zeros = {c.name: 0 for c in table.c if c.name not in key and c.name != "id"}
    try:
        with db.begin_nested():
            db.execute(insert(table).values(**key, **(zeros | increments)))
    except IntegrityError:
        db.execute(update(table).where(same).values(**add))


def _sqlite_pragmas(connection, _record) -> None:
    """WAL (readers never wait for the writer), a busy timeout, foreign keys on."""
    cursor = connection.cursor()
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
    cursor.execute("PRAGMA foreign_keys=ON")
    cursor.close()
