"""The cell profiles a server was given (`graspd serve --cells DIR`), reloaded without a restart:
the folder is looked at again when a lookup comes more than `rescan_s` after the last look, and
a file whose size or modification time changed (or that of the mesh it names) is read again. A
file that turns invalid keeps serving its last valid version (logged, and shown in GET
/v1/cells) until it is fixed."""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from pydantic import BaseModel, Field

from service.core.cell import CELL_NAME, Cell, load_cell
from service.core.errors import CellProfileError, UnknownCellError
from service.perception.localization.mesh_model import load_bin_mesh

log = logging.getLogger("graspd.cells")


class CellEntry(BaseModel):
    """One profile file as the server sees it (GET /v1/cells)."""

    name: str
    file: str
    container: str = Field(description="bin or surface, and the size as far as given")
    pose: str = Field(description="fixed, prior (with its window) or none")
    loaded: bool = Field(description="a valid version is being served")
    error: str = Field("", description="why the file on disk is not being served")


@dataclass
class _Loaded:
    stamp: tuple[int, ...]
    """(size, mtime_ns) of the file, and of its mesh, when they were read."""
    cell: Cell | None
    error: str


class CellRegistry:
    """Thread-safe lookups of cell profiles by name, from one folder."""

    def __init__(self, folder: Path | None, rescan_s: float = 1.0) -> None:
        self.folder, self.rescan_s = folder, rescan_s
        self._lock = threading.Lock()
        self._cells: dict[str, _Loaded] = {}
        self._scanned = -float("inf")
        if folder is not None:
            if not folder.is_dir():
                raise ValueError(f"--cells {folder}: not a folder of cell profiles")
            self._rescan()
            broken = {n: c.error for n, c in self._cells.items() if c.cell is None}
            if broken:
                raise CellProfileError("; ".join(broken.values()))

    def get(self, name: str) -> Cell:
        """A cell's profile (and mesh); UnknownCellError saying which cells there are."""
        with self._lock:
            self._maybe_rescan()
            loaded = self._cells.get(name)
            known = sorted(n for n, c in self._cells.items() if c.cell is not None)
        if loaded is not None and loaded.cell is not None:
            return loaded.cell
        if self.folder is None:
            raise UnknownCellError(
                f"cell {name!r}: this server has no cell profiles (start it with --cells DIR)"
            )
        if loaded is not None:
            raise UnknownCellError(f"cell {name!r}: its profile is invalid: {loaded.error}")
        raise UnknownCellError(
            f"cell {name!r}: no profile {name}.json in {self.folder} (known: "
            f"{', '.join(known) or 'none'})"
        )

    def entries(self) -> list[CellEntry]:
        """Every profile file, valid or not, by name."""
        with self._lock:
            self._maybe_rescan()
            cells = dict(self._cells)
        return [_entry(name, self.folder / f"{name}.json", c) for name, c in sorted(cells.items())]

    def _maybe_rescan(self) -> None:
        if self.folder is not None and time.monotonic() - self._scanned >= self.rescan_s:
            self._rescan()

    def _rescan(self) -> None:
        self._scanned = time.monotonic()
        seen = {}
        for path in sorted(self.folder.glob("*.json")):
            if not CELL_NAME.match(path.stem):
                continue
            seen[path.stem] = path
        for name in set(self._cells) - set(seen):
            log.info("cell profile removed", extra={"cell": name})
            del self._cells[name]
        for name, path in seen.items():
            old = self._cells.get(name)
            mesh = old.cell.profile.mesh if old is not None and old.cell is not None else None
            if old is not None and old.stamp == _stamp(path, mesh):
                continue
            try:
                cell, error = _load(name, path), ""
            except CellProfileError as exc:
                cell, error = None, str(exc)
            kept = cell or (old.cell if old is not None else None)
            stamp = _stamp(path, kept.profile.mesh if kept is not None else None)
            if cell is None and kept is not None:
                log.error(
                    "cell profile invalid: the last valid version is still served",
                    extra={"cell": name, "error": error},
                )
            elif cell is None:
                log.error("cell profile invalid", extra={"cell": name, "error": error})
            else:
                log.info("cell profile loaded", extra={"cell": name, "file": str(path)})
            self._cells[name] = _Loaded(stamp, kept, error)


def _load(name: str, path: Path) -> Cell:
    profile = load_cell(path)
    mesh = None if profile.mesh is None else load_bin_mesh(path.parent / profile.mesh)
    return Cell(name, profile, mesh)


def _stamp(path: Path, mesh: str | None) -> tuple[int, ...]:
    """What changes when a profile, or the mesh it names, is written again (or removed)."""
    stamp: tuple[int, ...] = ()
    for file in (path,) if mesh is None else (path, path.parent / mesh):
        try:
            info = file.stat()
            stamp += (info.st_size, info.st_mtime_ns)
        except OSError:
            stamp += (-1, -1)
    return stamp


def _entry(name: str, path: Path, loaded: _Loaded) -> CellEntry:
    if loaded.cell is None:
        return CellEntry(
            name=name, file=str(path), container="", pose="", loaded=False, error=loaded.error
        )
    profile = loaded.cell.profile
    c = profile.container
    sides = [f"{v:g}" for v in (c.length_m, c.width_m, c.height_m) if v is not None]
    pose = profile.pose
    if pose is None:
        where = "none"
    elif pose.fixed:
        where = "fixed"
    else:
        where = f"prior, window {pose.window_m * 100:g} cm"
    return CellEntry(
        name=name,
        file=str(path),
        container=c.kind
        + (f" {' x '.join(sides)} m" if sides else "")
        + (f", mesh {profile.mesh}" if profile.mesh else ""),
        pose=where,
        loaded=True,
        error=loaded.error,
    )
