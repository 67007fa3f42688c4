"""`graspd cell init` and `graspd cell check`: commissioning a robot cell from one scene, and
checking later that its bin has not moved.

init localizes the bin without a prior, writes the cell's profile (cameras, container with the
measured size, the fitted pose as the prior) and draws the fit over the first camera's image
for the engineer to confirm. check localizes a new scene of the cell without a prior and says
how far the bin moved from the commissioned pose."""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np

from service.core.bin_mesh import BinMesh
from service.core.cell import CellProfile, PosePriorSpec, cell_name, load_cell, write_cell
from service.core.errors import EXIT_BIN_NOT_FOUND, EXIT_REFUSED, GraspdError
from service.core.scene import SCENE_FILE, Scene, build_scene, parse_scene_spec


def add_cell_parser(sub: argparse._SubParsersAction) -> None:
    """`graspd cell init` and `graspd cell check`."""
    cell = sub.add_parser(
        "cell",
        help="commission a robot cell (init) and check that its bin has not moved (check)",
        description="Cell profiles (cells/NAME.json) tell `graspd serve --cells DIR` what a "
        "fixed cell knows: its cameras, its container, where the bin is and its end "
        "effectors. A request that names its cell may then send only its images.",
    )
    commands = cell.add_subparsers(dest="cell_command", required=True)
    init = commands.add_parser(
        "init",
        help="commission a cell from one scene: localize, write the profile, draw the fit",
        description="Localize the bin of a scene folder (scene format v1) without a prior, "
        "write the cell's profile with the scene's cameras, the container and its measured "
        "size, and the fitted pose as the prior; draw the fit over the first camera's image "
        "(NAME.png beside the profile) to confirm it. A suspect fit is refused unless "
        "--accept-suspect. Exit status: 0 written, 2 the scene or an option refused, 3 no "
        "bin found or the fit suspect.",
    )
    init.add_argument("scene", type=Path, help="scene folder of the cell, with its bin in view")
    init.add_argument("--out", type=Path, required=True, help="the profile to write: NAME.json")
    init.add_argument("--overlay", type=Path, help="where to draw the fit (default NAME.png)")
    init.add_argument(
        "--mesh",
        type=Path,
        help="the container's inner surfaces as STL, OBJ or PLY (bin frame: origin at the "
        "inner floor's centre, x along the length, z up; metres), for odd bins and "
        "compartments: registered in place of the box model, and copied beside the profile",
    )
    init.add_argument(
        "--fixed",
        action="store_true",
        help="the bin cannot move (a fixture): requests use the pose without localizing",
    )
    init.add_argument(
        "--window-m",
        type=float,
        default=PosePriorSpec.model_fields["window_m"].default,
        help="how far the bin may move before it is refused (m)",
    )
    init.add_argument(
        "--accept-suspect",
        action="store_true",
        help="write the profile even when the fit is suspect (check the overlay!)",
    )
    init.set_defaults(run=_run_init)
    check = commands.add_parser(
        "check",
        help="re-localize a new scene of a cell and report how far its bin moved",
        description="Localize the bin of a new scene of the cell without a prior and compare "
        "it with the commissioned pose. The scene folder may hold a scene.json, or only the "
        "images the profile's cameras name. Exit status: 0 within the profile's window, 2 "
        "the profile or scene refused, 3 no bin found, or the bin moved beyond the window "
        "(re-commission it, or --update).",
    )
    check.add_argument("profile", type=Path, help="the cell's profile: NAME.json")
    check.add_argument("scene", type=Path, help="a new scene folder of the cell")
    check.add_argument("--overlay", type=Path, help="draw the new fit (PNG)")
    check.add_argument("--update", action="store_true", help="write the new pose into the profile")
    check.add_argument("--json", action="store_true", help="print one JSON object")
    check.set_defaults(run=_run_check)


def _mesh(path: Path) -> BinMesh:
    from service.perception.localization.mesh_model import load_bin_mesh

    return load_bin_mesh(path)


def _draw(scene: Scene, fit, path: Path, name: str) -> None:
    from service.grasping.drawing import draw_bin

    size = " x ".join(f"{s:.3f}" for s in fit.size_m)
    caption = f"cell {name}: {size} m, confidence {fit.confidence:.2f}"
    if fit.suspect:
        caption += " (SUSPECT)"
    path.parent.mkdir(parents=True, exist_ok=True)
    draw_bin(scene.views[0], fit.T_world_bin, fit.size_m, fit.wall_slope, caption).save(path)


def _refused(exc: Exception) -> int:
    """Say what was wrong with the input; its exit status."""
    print(f"error: {exc}", file=sys.stderr)
    return exc.kind.exit_status if isinstance(exc, GraspdError) else EXIT_REFUSED


def _run_init(args: argparse.Namespace) -> int:
    from service.perception.commissioning import commissioned_profile, unaided_fit

    try:
        cell_name(args.out)
        raw = json.loads((args.scene / SCENE_FILE).read_bytes())
        spec = parse_scene_spec(raw, str(args.scene / SCENE_FILE))
        scene = build_scene(spec, lambda name: (args.scene / name).read_bytes(), str(args.scene))
        PosePriorSpec(T_world_bin=np.eye(4).tolist(), window_m=args.window_m)
        mesh = None if args.mesh is None else _mesh(args.mesh)
    except (OSError, ValueError, GraspdError) as exc:
        return _refused(exc)
    try:
        fit = unaided_fit(scene, mesh)
    except GraspdError as exc:
        print(f"error: {args.scene}: {exc}", file=sys.stderr)
        return exc.kind.exit_status
    overlay = args.overlay or args.out.with_suffix(".png")
    _draw(scene, fit, overlay, args.out.stem)
    for warning in fit.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    if fit.suspect and not args.accept_suspect:
        print(
            f"error: the fit is suspect (confidence {fit.confidence:.2f}); look at {overlay}: "
            "if the drawn bin is right, run again with --accept-suspect; if not, give the "
            "bin's size in scene.json or use another scene",
            file=sys.stderr,
        )
        return EXIT_BIN_NOT_FOUND
    if args.mesh is not None:
        beside = args.out.parent / args.mesh.name
        args.out.parent.mkdir(parents=True, exist_ok=True)
        if beside.resolve() != args.mesh.resolve():
            shutil.copyfile(args.mesh, beside)
    profile = commissioned_profile(
        spec,
        fit,
        str(args.scene),
        fixed=args.fixed,
        window_m=args.window_m,
        mesh=None if args.mesh is None else args.mesh.name,
    )
    write_cell(args.out, profile)
    c = profile.container
    print(
        f"cell {args.out.stem}: {c.kind} {c.length_m:.3f} x {c.width_m:.3f} x {c.height_m:.3f} m, "
        f"confidence {fit.confidence:.2f}; profile {args.out}, fit drawn in {overlay} "
        "(green: rim, yellow: floor): check it before serving"
    )
    return 0


class Drift:
    """How far a new fit lies from the commissioned pose: distance and height change (m), the
    turn about the vertical modulo the bin's half turn, and the tilt (radians)."""

    def __init__(self, T_new: np.ndarray, T_commissioned: np.ndarray) -> None:
        offset = T_new[:3, 3] - T_commissioned[:3, 3]
        up = T_commissioned[:3, 2]
        self.moved_m = float(np.linalg.norm(offset))
        self.height_m = float(offset @ up)
        R_turned = T_commissioned[:3, :3].T @ T_new[:3, :3]
        yaw = np.arctan2(R_turned[1, 0], R_turned[0, 0])
        self.yaw_rad = float((yaw + np.pi / 2) % np.pi - np.pi / 2)
        self.tilt_rad = float(np.arccos(np.clip(T_new[:3, 2] @ up, -1.0, 1.0)))


def _run_check(args: argparse.Namespace) -> int:
    from service.perception.commissioning import rounded_pose, unaided_fit

    try:
        profile = load_cell(args.profile)
        scene = _cell_scene(args.scene, profile)
        mesh = None if profile.mesh is None else _mesh(args.profile.parent / profile.mesh)
    except (OSError, ValueError, GraspdError) as exc:
        return _refused(exc)
    if profile.pose is None:
        print(f"error: {args.profile}: has no commissioned pose to check against", file=sys.stderr)
        return EXIT_REFUSED
    try:
        fit = unaided_fit(scene, mesh)
    except GraspdError as exc:
        print(f"error: {args.scene}: {exc}", file=sys.stderr)
        return exc.kind.exit_status
    if args.overlay:
        _draw(scene, fit, args.overlay, args.profile.stem)
    pose = profile.pose
    drift = Drift(fit.T_world_bin, np.asarray(pose.T_world_bin))
    within = drift.moved_m <= pose.window_m and abs(drift.yaw_rad) <= pose.window_rad
    report = {
        "cell": args.profile.stem,
        "moved_m": round(drift.moved_m, 4),
        "height_change_m": round(drift.height_m, 4),
        "yaw_rad": round(drift.yaw_rad, 5),
        "tilt_rad": round(drift.tilt_rad, 5),
        "within_window": within,
        "confidence": round(fit.confidence, 4),
        "suspect": fit.suspect,
        "warnings": fit.warnings,
    }
    updated = args.update and not fit.suspect
    if updated:
        pose_now = pose.model_copy(update={"T_world_bin": rounded_pose(fit.T_world_bin)})
        write_cell(args.profile, profile.model_copy(update={"pose": pose_now}))
    if args.json:
        print(json.dumps(report | {"updated": updated}))
    else:
        verdict = "within its window" if within else "BEYOND its window"
        print(
            f"cell {args.profile.stem}: the bin moved {drift.moved_m * 1000:.1f} mm "
            f"(height {drift.height_m * 1000:+.1f} mm), turned {np.degrees(drift.yaw_rad):+.2f} "
            f"deg, tilted {np.degrees(drift.tilt_rad):.2f} deg since commissioning: {verdict} "
            f"({pose.window_m * 1000:.0f} mm, {np.degrees(pose.window_rad):.1f} deg); "
            f"confidence {fit.confidence:.2f}"
        )
        for warning in fit.warnings:
            print(f"warning: {warning}")
        if updated:
            print(f"updated the commissioned pose in {args.profile}")
    if args.update and fit.suspect:
        print("error: the new fit is suspect: the profile was not updated", file=sys.stderr)
        return EXIT_BIN_NOT_FOUND
    return 0 if within or updated else EXIT_BIN_NOT_FOUND


def _cell_scene(folder: Path, profile: CellProfile) -> Scene:
    """A scene of the cell: the folder's scene.json completed from the profile, or the
    profile's cameras alone when it has none."""
    path = folder / SCENE_FILE
    raw = json.loads(path.read_bytes()) if path.is_file() else None
    spec = parse_scene_spec(profile.scene_json(raw), str(path))
    return build_scene(spec, lambda name: (folder / name).read_bytes(), str(folder))
