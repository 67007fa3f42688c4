"""The console's pages and their data (FastAPI routes, Jinja2 templates). Pages are open to
read; what changes something (commissioning a cell; feedback goes through POST /v1/feedback)
needs the API key when the server has one. Everything it serves comes from this package or
the plotly package: it works with no internet."""

from __future__ import annotations

import asyncio
import base64
import io
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib import resources
from pathlib import Path
from urllib.parse import quote

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import HTMLResponse, JSONResponse, Response
from fastapi.templating import Jinja2Templates
from pydantic import BaseModel, Field
from sqlalchemy.exc import SQLAlchemyError

from service.api.headers import presented_key
from service.api.schemas import PICK_OUTCOMES, StatsRow
from service.console.figures import cloud_figure, failures_figure, success_figure
from service.console.pictures import depth_picture, grasps_picture, recorded_scene
from service.core.cell import CELL_NAME, CellProfile, write_cell
from service.core.errors import (
    GraspdError,
    PayloadTooLargeError,
    RequestError,
    SceneError,
    UnauthenticatedError,
    UnknownRequestError,
    load_json,
)
from service.core.scene import SCENE_FILE, build_scene, declared_pixels, parse_scene_spec
from service.core.version import code_version
from service.grasping.drawing import draw_bin
from service.perception.commissioning import commissioned_profile, unaided_fit
from service.records.store import RecordStore
from service.records.summary import decode_cloud

ROOT = "/console"
NO_CELL = "-"
"""The path segment of the requests that named no cell (never a cell's name)."""
RECENT_REQUESTS = 50
"""Requests listed on a cell's page."""
UPLOAD_FILES = 40
"""Most files a commissioning upload may have (scene.json and 16 views' two images)."""
DROP_TESTS = (
    "examined",
    "support",
    "walls",
    "seal",
    "reach",
    "depth",
    "friction",
    "workspace",
    "avoid",
    "spacing",
)
"""The columns of a request's dropped-candidates table: candidates examined, then DropCounts'
tests in their order."""
PLOTLY_JS = resources.files("plotly") / "package_data" / "plotly.min.js"
STATIC = resources.files("service.console") / "static"
STATIC_TYPES = {".css": "text/css", ".js": "text/javascript"}
STATIC_MAX_AGE_S = 3600
"""Browsers keep the console's scripts (plotly.js is 4.8 MB) this long before asking again."""

templates = Jinja2Templates(directory=str(resources.files("service.console") / "templates"))
templates.env.filters["when"] = lambda t: datetime.fromtimestamp(t, UTC).strftime(
    "%Y-%m-%d %H:%M:%S"
)
templates.env.filters["segment"] = lambda text: quote(str(text), safe="")
templates.env.filters["rate"] = lambda r: (
    "-"
    if r.success_rate is None
    else f"{r.success_rate:.0%} [{r.interval95[0]:.0%}, {r.interval95[1]:.0%}]"
)


@dataclass(frozen=True)
class ConsoleBackend:
    """What the console reads from the running server (service.serve builds it)."""

    store: Callable[[], RecordStore]
    """The pick records; raises StorageUnavailableError when there are none now."""
    profiles: Callable[[], list[tuple[str, str]]]
    """(name, one-line status) of each cell profile served."""
    authorized: Callable[[str | None], bool]
    key_required: bool
    retention_days: float
    cells_folder: Path | None
    max_request_pixels: int


class SaveCell(BaseModel):
    """A commissioned profile to write into the server's --cells folder."""

    name: str = Field(pattern=CELL_NAME.pattern)
    profile: CellProfile
    overwrite: bool = False


def create_console(backend: ConsoleBackend) -> APIRouter:
    """The console's routes, under /console."""
    router = APIRouter(prefix=ROOT, include_in_schema=False)

    def page(request: Request, template: str, title: str, status: int = 200, **context):
        context.setdefault("storage_error", "")
        return templates.TemplateResponse(
            request,
            template,
            {
                "title": title,
                "root": ROOT,
                "version": code_version(),
                "key_required": backend.key_required,
                "window_days": f"{backend.retention_days:g}",
                **context,
            },
            status_code=status,
        )

    def since() -> float:
        return time.time() - backend.retention_days * 86_400

    def require_key(request: Request) -> None:
        if not backend.authorized(presented_key(request.headers)):
            raise UnauthenticatedError("missing or wrong API key: enter it at the top right")

    @router.get("", response_class=HTMLResponse)
    def cells(request: Request):
        profiles = dict(backend.profiles())
        try:
            store = backend.store()
            latest = store.cells()
            rows = store.stats(since()).rows
        except (GraspdError, SQLAlchemyError) as exc:
            return page(request, "cells.html", "Cells", 503, cells=[], storage_error=str(exc))
        shown = []
        for name in sorted(set(profiles) | set(latest), key=lambda n: (n == "", n)):
            request_id = latest.get(name)
            summary = store.summary(request_id) if request_id else None
            shown.append(
                {
                    "key": name or NO_CELL,
                    "label": name or "requests naming no cell",
                    "profile": profiles.get(name, ""),
                    "last": summary,
                    "scene_kept": summary is not None and store.scene_kept(summary.request_id),
                    "rows": [r for r in rows if r.cell == name],
                }
            )
        return page(request, "cells.html", "Cells", cells=shown, cells_folder=backend.cells_folder)

    @router.get("/stats", response_class=HTMLResponse)
    def stats(request: Request):
        try:
            rows = backend.store().stats(since()).rows
        except (GraspdError, SQLAlchemyError) as exc:
            return page(request, "stats.html", "Statistics", 503, rows=[], storage_error=str(exc))
        return page(request, "stats.html", "Statistics", rows=rows)

    @router.get("/cells/{key}", response_class=HTMLResponse)
    def cell(request: Request, key: str):
        name = "" if key == NO_CELL else key
        title = f"Cell {name}" if name else "Requests naming no cell"
        try:
            store = backend.store()
            rows: list[StatsRow] = store.stats(since(), name).rows
            recent = store.recent(name, RECENT_REQUESTS)
            hours = store.attempts_by_hour(name, since())
        except (GraspdError, SQLAlchemyError) as exc:
            return page(
                request,
                "cell.html",
                title,
                503,
                rows=[],
                recent=[],
                success=success_figure([]),
                failures=failures_figure({}),
                storage_error=str(exc),
            )
        outcomes: dict[str, int] = {}
        for r in rows:
            for o, n in r.outcomes.items():
                outcomes[o] = outcomes.get(o, 0) + n
        return page(
            request,
            "cell.html",
            title,
            rows=rows,
            recent=recent,
            success=success_figure(hours),
            failures=failures_figure(outcomes),
        )

    def summary_of(request_id: str):
        summary = backend.store().summary(request_id)
        if summary is None:
            raise UnknownRequestError(f"request {request_id!r} is not recorded (or expired)")
        return summary

    @router.get("/requests/{request_id}", response_class=HTMLResponse)
    def request_page(request: Request, request_id: str):
        try:
            store = backend.store()
            summary = summary_of(request_id)
            reports = store.reports(request_id)
        except UnknownRequestError as exc:
            return page(request, "missing.html", "Request not found", 404, message=str(exc))
        except (GraspdError, SQLAlchemyError) as exc:
            return page(request, "missing.html", "Request", 503, message="", storage_error=str(exc))
        cloud = store.cloud(request_id)
        return page(
            request,
            "request.html",
            f"Request {request_id}",
            s=summary,
            reports=reports,
            outcomes=PICK_OUTCOMES,
            drop_tests=[t for t in DROP_TESTS if any(t in d for d in summary.dropped.values())],
            points=len(decode_cloud(cloud)["points_bin"]) if cloud else 0,
        )

    @router.get("/requests/{request_id}/cloud.json")
    def cloud_json(request_id: str):
        summary = summary_of(request_id)
        cloud = backend.store().cloud(request_id)
        if cloud is None:
            raise UnknownRequestError(
                f"request {request_id!r}: its points are past the scene retention "
                "(recording.scene_retention_days)"
            )
        figure = cloud_figure(decode_cloud(cloud), summary.grasps, summary.bin_size_m)
        return JSONResponse(figure)

    def kept_scene(request_id: str):
        summary = summary_of(request_id)
        scene = recorded_scene(summary, backend.store().images(request_id))
        if scene is None:
            raise UnknownRequestError(
                f"request {request_id!r}: images {summary.images_note or 'expired'}"
            )
        return summary, scene

    @router.get("/requests/{request_id}/picture.png")
    def picture(request_id: str):
        summary, scene = kept_scene(request_id)
        return Response(grasps_picture(summary, scene), media_type="image/png")

    @router.get("/requests/{request_id}/depth.png")
    def depth(request_id: str):
        _, scene = kept_scene(request_id)
        return Response(depth_picture(scene), media_type="image/png")

    @router.get("/commission", response_class=HTMLResponse)
    def commission_page(request: Request):
        return page(
            request,
            "commission.html",
            "Commission a cell",
            cells_folder=backend.cells_folder,
        )

    @router.post("/commission/fit")
    async def commission_fit(request: Request):
        """Localize the bin of an uploaded scene (scene.json and its images) without a prior;
        the fit drawn, and the profile it gives."""
        require_key(request)
        form = await request.form(max_files=UPLOAD_FILES, max_fields=10)
        files = {}
        for _, part in form.multi_items():
            if hasattr(part, "read"):
                files[Path(part.filename or "").name] = await part.read()
        if SCENE_FILE not in files:
            raise SceneError(
                f"upload: no {SCENE_FILE} among the files ({', '.join(sorted(files)) or 'none'})"
            )
        spec = parse_scene_spec(load_json(files[SCENE_FILE], SCENE_FILE, SceneError), SCENE_FILE)
        pixels = declared_pixels(spec, _reader(files), "upload")
        if pixels > backend.max_request_pixels:
            raise PayloadTooLargeError(
                f"the scene's views have {pixels / 1e6:.1f} megapixels, over the "
                f"{backend.max_request_pixels / 1e6:.1f} a request may have"
            )
        fixed = form.get("fixed") == "on"
        scene = build_scene(spec, _reader(files), "upload")
        fit = await asyncio.to_thread(unaided_fit, scene)
        size = " x ".join(f"{s:.3f}" for s in fit.size_m)
        caption = f"{size} m, confidence {fit.confidence:.2f}" + (
            " (SUSPECT)" if fit.suspect else ""
        )
        image = draw_bin(scene.views[0], fit.T_world_bin, fit.size_m, fit.wall_slope, caption)
        buffer = io.BytesIO()
        image.save(buffer, format="PNG")
        stamp = datetime.now(UTC).isoformat(timespec="seconds")
        profile = commissioned_profile(spec, fit, f"console upload {stamp}", fixed=fixed)
        return {
            "picture_png": base64.b64encode(buffer.getvalue()).decode("ascii"),
            "profile": profile.model_dump(mode="json", exclude_none=True),
            "confidence": round(fit.confidence, 4),
            "suspect": fit.suspect,
            "warnings": fit.warnings,
            "summary": f"{spec.bin.kind if spec.bin else 'bin'} {size} m, confidence "
            f"{fit.confidence:.2f}"
            + ("; SUSPECT: check the picture before saving" if fit.suspect else "")
            + "".join(f"; {w}" for w in fit.warnings),
        }

    @router.post("/commission/save")
    def commission_save(request: Request, body: SaveCell):
        """Write the profile as NAME.json into the server's --cells folder (served within a
        second)."""
        require_key(request)
        if backend.cells_folder is None:
            raise RequestError(
                "the server has no --cells folder: start it with --cells DIR to save profiles "
                "from the console (or save the profile shown as DIR/NAME.json yourself)"
            )
        path = backend.cells_folder / f"{body.name}.json"
        if path.exists() and not body.overwrite:
            raise RequestError(f"cell {body.name} exists ({path}); tick overwrite to replace it")
        write_cell(path, body.profile)
        return {"path": str(path), "cell": body.name}

    @router.get("/static/{name}")
    def static(name: str):
        cache = {"Cache-Control": f"max-age={STATIC_MAX_AGE_S}"}
        if name == "plotly.min.js":
            return Response(PLOTLY_JS.read_bytes(), media_type="text/javascript", headers=cache)
        file = STATIC / name
        suffix = Path(name).suffix
        if "/" in name or suffix not in STATIC_TYPES or not file.is_file():
            raise HTTPException(404, f"no console file {name!r}")
        return Response(file.read_bytes(), media_type=STATIC_TYPES[suffix], headers=cache)

    return router


def _reader(files: dict[str, bytes]):
    def read(name: str) -> bytes:
        if name not in files:
            raise SceneError(
                f"upload: {name} named in {SCENE_FILE} but not uploaded (uploaded: "
                f"{', '.join(sorted(files))})"
            )
        return files[name]

    return read
