"""`graspd` command line: one program, one subcommand per job."""

from __future__ import annotations

import argparse
import os
import sys
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

from pydantic import ValidationError

from service.config import LocalizationConfig, PipelineConfig
from service.errors import BinNotFoundError, SceneError, describe_validation_error

if TYPE_CHECKING:
    from service.schemas import PreprocessReport

EXIT_USAGE = 2
EXIT_BAD_SCENE = 2
EXIT_BIN_NOT_FOUND = 3


def sample_scene_dir() -> Path:
    """The bundled sample scene (a rendered bin, size given)."""
    return Path(str(resources.files("service") / "samples" / "bin-scene"))


def _env(name: str, default, cast):
    """A flag's default: environment variable `name` when set, else `default`."""
    raw = os.environ.get(name)
    if raw is None:
        return default
    try:
        return cast(raw)
    except ValueError:
        raise SystemExit(f"error: {name}={raw!r} is not a valid {cast.__name__}") from None


def _preprocess_parser(sub: argparse._SubParsersAction) -> None:
    defaults = PipelineConfig()
    p = sub.add_parser(
        "preprocess",
        help="localize the bin and turn a scene into the bin-frame cloud the models read",
        description=(
            "Read a scene folder (scene format v1: scene.json plus colour and depth images), "
            "localize the bin, crop, downsample, filter and estimate normals in the bin frame, "
            "and sample the network inputs. Prints the bin pose, fit quality, bin size, point "
            "counts and milliseconds per stage. Exit status: 0 ok, 2 malformed scene or "
            "invalid option, 3 bin not found. Every option can also be set by the "
            "environment variable named in its help; a flag wins over the variable."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "scene",
        nargs="?",
        type=Path,
        default=None,
        help="scene folder (default: the bundled sample scene)",
    )
    p.add_argument("--out", type=Path, help="write the bin-frame cloud (colours, normals) as PLY")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument(
        "--overlay",
        type=Path,
        help="write a PNG of the first camera's colour image with the fitted bin drawn",
    )
    loc = defaults.localization
    for flag, env, cast, default, text in (
        ("--seed", "GRASPD_SEED", int, defaults.seed, "seed of the point sampling"),
        (
            "--num-points",
            "GRASPD_NUM_POINTS",
            int,
            defaults.num_points,
            "points sampled for the networks",
        ),
        (
            "--min-fit-quality",
            "GRASPD_MIN_FIT_QUALITY",
            float,
            loc.min_fit_quality,
            "least fraction of each visible part of the bin (rim, walls, floor) that must lie "
            "on the data",
        ),
        (
            "--rim-width",
            "GRASPD_RIM_WIDTH",
            float,
            loc.rim_width_m,
            "band (m) just outside the bin's opening where its top edge is looked for",
        ),
    ):
        p.add_argument(
            flag, type=cast, default=_env(env, default, cast), help=f"{text} (env {env})"
        )
    p.set_defaults(run=_run_preprocess)


def _run_preprocess(args: argparse.Namespace) -> int:
    from service.pipeline import preprocess
    from service.scene import load_scene
    from service.schemas import PreprocessReport

    try:
        config = PipelineConfig(
            seed=args.seed,
            num_points=args.num_points,
            localization=LocalizationConfig(
                min_fit_quality=args.min_fit_quality, rim_width_m=args.rim_width
            ),
        )
    except ValidationError as exc:
        print(f"error: invalid option: {describe_validation_error(exc)}", file=sys.stderr)
        return EXIT_USAGE
    folder = args.scene or sample_scene_dir()
    try:
        scene = load_scene(folder)
        result = preprocess(scene, config)
    except SceneError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_SCENE
    except BinNotFoundError as exc:
        print(f"error: {folder}: {exc}", file=sys.stderr)
        return EXIT_BIN_NOT_FOUND
    if args.out:
        _write_ply(args.out, result)
    if args.overlay:
        from service.draw import draw_bin

        args.overlay.parent.mkdir(parents=True, exist_ok=True)
        draw_bin(scene.views[0], result.T_world_bin, result.bin_size_m).save(args.overlay)
    report = PreprocessReport.from_result(str(folder), result)
    print(report.model_dump_json() if args.json else _text(report))
    return 0


def _text(r: PreprocessReport) -> str:
    size = " x ".join(f"{v:.3f}" for v in r.bin_size_m)
    measured = [
        n for n, m in zip(("length", "width", "height"), r.bin_size_measured, strict=True) if m
    ]
    lines = [f"scene      {r.scene}"]
    if r.localized:
        parts = ", ".join(f"{k} {v:.2f}" for k, v in r.part_quality.items())
        rmse = "n/a" if r.fit_rmse_m is None else f"{1000 * r.fit_rmse_m:.1f} mm"
        lines.append(f"bin fit    quality {r.fit_quality:.2f} ({parts}), rmse {rmse}")
    else:
        lines.append("bin fit    pose given in scene.json (not localized)")
    note = f" (measured: {', '.join(measured)})" if measured else ""
    lines.append(f"bin size   {size} m{note}")
    lines.append("T_world_bin")
    lines += ["  " + " ".join(f"{v:9.4f}" for v in row) for row in r.T_world_bin]
    lines.append(
        "points     "
        + ", ".join(f"{k} {v}" for k, v in r.num_points.items())
        + f", sampled {r.sampled_points}"
        + (" (with replacement)" if r.sampled_with_replacement else "")
    )
    lines.append("ms         " + ", ".join(f"{k} {v:.0f}" for k, v in r.timings_ms.items()))
    lines += [f"warning    {w}" for w in r.warnings]
    return "\n".join(lines)


def _write_ply(path: Path, result) -> None:
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(result.points_bin.astype(float)))
    cloud.colors = o3d.utility.Vector3dVector(result.colors.astype(float))
    cloud.normals = o3d.utility.Vector3dVector(result.normals_bin.astype(float))
    path.parent.mkdir(parents=True, exist_ok=True)
    if not o3d.io.write_point_cloud(str(path), cloud):
        raise SystemExit(f"error: could not write {path}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspd",
        description="Grasp detection for bin picking: RGB-D scenes in, bin-frame clouds "
        "(and, with the models, ranked grasps) out.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    _preprocess_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
