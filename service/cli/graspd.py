"""`graspd` command line: one program, one subcommand per job (serve, detect, feedback,
preprocess, cell).

Exit statuses come from the error kinds (service.core.errors): 0 ok, 2 the scene, request or an
option refused, 3 bin not found, 4 the server busy, unreachable or failing."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from pydantic_settings import BaseSettings, SettingsConfigDict

from service.api.schemas import DEFAULT_MIN_DISTANCE_M, DEFAULT_TOP_K
from service.cli.commission import add_cell_parser
from service.cli.options import OptionError, add_settings_flags, settings_from_flags
from service.core.config import LocalizationConfig, PipelineConfig
from service.core.errors import EXIT_REFUSED, BinNotFoundError, GraspdError
from service.serve.settings import ServerSettings

if TYPE_CHECKING:
    from service.perception.pipeline import PreprocessResult
    from service.perception.preprocess_report import PreprocessReport


class PreprocessOptions(BaseSettings):
    """The pipeline settings `graspd preprocess` takes as flags and GRASPD_* variables; each
    field is the pipeline's own (service.core.config), so its default and meaning are too."""

    model_config = SettingsConfigDict(env_prefix="GRASPD_", extra="forbid", frozen=True)

    seed: int = PipelineConfig.model_fields["seed"]
    num_points: int = PipelineConfig.model_fields["num_points"]
    min_confidence: float = LocalizationConfig.model_fields["min_confidence"]
    rim_width: float = LocalizationConfig.model_fields["rim_width_m"]

    def pipeline(self) -> PipelineConfig:
        return PipelineConfig(
            seed=self.seed,
            num_points=self.num_points,
            localization=LocalizationConfig(
                min_confidence=self.min_confidence, rim_width_m=self.rim_width
            ),
        )


def _preprocess_parser(sub: argparse._SubParsersAction) -> None:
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
    add_settings_flags(p, PreprocessOptions)
    p.set_defaults(run=_run_preprocess)


def _run_preprocess(args: argparse.Namespace) -> int:
    from service.core.scene import load_scene, sample_scene_dir
    from service.perception.pipeline import preprocess
    from service.perception.preprocess_report import PreprocessReport

    config = settings_from_flags(PreprocessOptions, args).pipeline()
    folder = args.scene or sample_scene_dir()
    try:
        scene = load_scene(folder)
        result = preprocess(scene, config)
    except GraspdError as exc:
        where = f"{folder}: " if isinstance(exc, BinNotFoundError) else ""
        print(f"error: {where}{exc}", file=sys.stderr)
        return exc.kind.exit_status
    if args.out:
        _write_ply(args.out, result)
    if args.overlay:
        from service.grasping.drawing import draw_bin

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


def _write_ply(path: Path, result: PreprocessResult) -> None:
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(result.points_bin.astype(float)))
    cloud.colors = o3d.utility.Vector3dVector(result.colors.astype(float))
    cloud.normals = o3d.utility.Vector3dVector(result.normals_bin.astype(float))
    path.parent.mkdir(parents=True, exist_ok=True)
    if not o3d.io.write_point_cloud(str(path), cloud):
        raise SystemExit(f"error: could not write {path}")


def _serve_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "serve",
        help="run the grasp-detection service: HTTP and gRPC in one process",
        description=(
            "Serve grasp detection over HTTP (POST /v1/detect, GET /healthz, /readyz, "
            "/v1/models, /metrics, OpenAPI at /docs) and gRPC (graspd.v1.Graspd: Detect, "
            "DetectStream; health and reflection). Loads the networks through their model cards "
            "in --models, warms up on the bundled sample scene, then logs 'serving' (JSON lines "
            "on stderr). SIGTERM or Ctrl-C stops accepting and lets in-flight requests finish "
            "(--grace-s). Every option can also be set by the environment variable named in its "
            "help; a flag wins over the variable."
        ),
    )
    add_settings_flags(p, ServerSettings)
    p.set_defaults(run=_run_serve)


def _run_serve(args: argparse.Namespace) -> int:
    import signal
    import threading

    from service.serve import logs
    from service.serve.servers import Servers

    settings = settings_from_flags(ServerSettings, args)
    logs.configure(settings.log_level)
    try:
        servers = Servers(settings)
        servers.start()
    except (GraspdError, OSError, RuntimeError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    # Python runs signal handlers in the main thread between bytecodes; a signal the kernel
    # hands to one of the servers' threads would not wake a wait without a timeout.
    while not stop.wait(0.2):
        pass
    servers.stop()
    return 0


def _server_flags(p: argparse.ArgumentParser) -> None:
    """--url and --api-key: the server a client command talks to."""
    p.add_argument(
        "--url",
        default=os.environ.get("GRASPD_URL", "http://127.0.0.1:8080"),
        help="http://HOST:PORT or grpc://HOST:PORT (env GRASPD_URL)",
    )
    p.add_argument(
        "--api-key", default=os.environ.get("GRASPD_API_KEY"), help="(env GRASPD_API_KEY)"
    )


def _detect_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "detect",
        help="send a scene to a running server and print the ranked grasps",
        description=(
            "Send a scene folder (scene format v1) to a graspd server over HTTP or gRPC and "
            "print its grasps, best first: a table, or with --json the response object exactly "
            "as the HTTP API returns it. Exit status: 0 ok, 2 the server refused the scene or "
            "request, 3 bin not found, 4 the server busy, unreachable or failing."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "scene",
        nargs="?",
        type=Path,
        default=None,
        help="scene folder (default: the bundled sample)",
    )
    _server_flags(p)
    p.add_argument(
        "--end-effector",
        choices=["suction", "gripper", "both"],
        default="both",
        help="which end effector(s) to detect for",
    )
    p.add_argument("--top-k", type=int, default=DEFAULT_TOP_K, help="grasps per end effector")
    p.add_argument(
        "--min-distance",
        type=float,
        default=DEFAULT_MIN_DISTANCE_M,
        help="least distance (m) between grasps",
    )
    p.add_argument(
        "--cell",
        default="",
        help="the commissioned cell the scene comes from (the server's --cells); the folder "
        "may then hold only the images its profile names",
    )
    p.add_argument("--json", action="store_true", help="print the response as JSON")
    p.add_argument("--picture", type=Path, help="write the image with the grasps drawn (PNG)")
    p.add_argument("--timeout", type=float, default=30.0, help="seconds to wait")
    p.set_defaults(run=_run_detect)


def _run_detect(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from service.api.schemas import DetectOptions
    from service.client import ClientError, GraspdClient, load_request
    from service.core.errors import describe_validation_error
    from service.core.scene import sample_scene_dir

    try:
        options = DetectOptions(
            end_effectors=[] if args.end_effector == "both" else [args.end_effector],
            top_k=args.top_k,
            min_distance_m=args.min_distance,
            picture=True if args.picture else None,
        )
        request = load_request(args.scene or sample_scene_dir(), options, cell=args.cell)
        client = GraspdClient(args.url, api_key=args.api_key, timeout_s=args.timeout)
    except ValidationError as exc:
        raise OptionError(describe_validation_error(exc)) from None
    except (OSError, ValueError, GraspdError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    try:
        with client:
            response = client.detect(request)
    except ClientError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.kind.exit_status
    if args.picture and response.picture_png:
        args.picture.parent.mkdir(parents=True, exist_ok=True)
        args.picture.write_bytes(response.picture_png)
    if args.json:
        print(response.model_dump_json(exclude_none=True))
        return 0
    print(_grasp_table(response))
    return 0


def _feedback_parser(sub: argparse._SubParsersAction) -> None:
    from service.api.schemas import PICK_OUTCOMES

    p = sub.add_parser(
        "feedback",
        help="tell a running server what the robot did with one of its grasps",
        description=(
            "Report the outcome of one grasp of an answered request (its request id, as "
            "`graspd detect` prints it, and the grasp's rank); the server counts it in its "
            "statistics (GET /v1/stats, the console). A second report of the same grasp "
            "replaces the first. Exit status: 0 stored, 2 refused (unknown request, rank not "
            "returned), 4 the server unreachable or its database unavailable."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("request_id", help="the request's id")
    p.add_argument("rank", type=int, help="the grasp's rank in that answer (1 is best)")
    p.add_argument("outcome", choices=PICK_OUTCOMES, help="what the robot did")
    p.add_argument("--note", default="", help="free text (e.g. the PLC's code)")
    _server_flags(p)
    p.set_defaults(run=_run_feedback)


def _run_feedback(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from service.client import ClientError, GraspdClient
    from service.core.errors import describe_validation_error

    try:
        with GraspdClient(args.url, api_key=args.api_key) as client:
            stored = client.feedback(args.request_id, args.rank, args.outcome, args.note)
    except ValidationError as exc:
        raise OptionError(describe_validation_error(exc)) from None
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    except ClientError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.kind.exit_status
    print(
        f"request {stored.request_id} rank {stored.rank} ({stored.end_effector}): "
        f"{stored.outcome}{' (replaced the earlier report)' if stored.replaced else ''}"
    )
    return 0


def _rate_text(rate) -> str:
    """A pick rate and where it may lie, in percent: `93% (88-98)`."""
    return f"{rate.rate:.0%} ({rate.low * 100:.0f}-{rate.high * 100:.0f})"


def _grasp_table(response) -> str:
    lines = [
        f"request {response.request_id}: {len(response.grasps)} grasps, "
        f"{response.timings_ms.get('total', 0):.0f} ms on the server; "
        + ", ".join(
            f"{e} by {s.scorer}" + (f" {s.model}" if s.model else "")
            for e, s in response.scorers.items()
        ),
        f"{'rank':>4} {'effector':8} {'score':>6} {'picks (low-high)':>16}  "
        f"{'x':>7} {'y':>7} {'z':>7}  {'qx':>7} {'qy':>7} {'qz':>7} {'qw':>7}  "
        f"{'angle':>5} {'width':>6}   (world frame, m)",
    ]
    for g in response.grasps:
        pose = g.poses.world or g.poses.bin or g.poses.camera
        p, q = pose.position, pose.orientation
        angle = "" if g.angle_index is None else f"{g.angle_index:5d}"
        width = "" if g.width_m is None else f"{g.width_m:6.3f}"
        rate = "" if g.pick_rate is None else _rate_text(g.pick_rate)
        lines.append(
            f"{g.rank:4d} {g.end_effector:8} {g.score:6.3f} {rate:>16}  "
            f"{p.x:7.3f} {p.y:7.3f} {p.z:7.3f}  "
            f"{q.x:7.3f} {q.y:7.3f} {q.z:7.3f} {q.w:7.3f}  {angle:>5} {width:>6}"
        )
    lines += [
        f"picks column, {e}: {s.calibration}" for e, s in response.scorers.items() if s.calibration
    ]
    lines += [f"warning {w}" for w in response.warnings]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspd",
        description="Grasp detection for bin picking: RGB-D scenes in, ranked 6-DoF suction "
        "and two-finger grasps out. `graspd serve` runs the HTTP and gRPC service; "
        "`graspd detect` asks one; `graspd feedback` reports a pick; `graspd preprocess` shows "
        "what the pipeline makes of a scene; `graspd cell` commissions a cell.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    _serve_parser(sub)
    _detect_parser(sub)
    _feedback_parser(sub)
    _preprocess_parser(sub)
    add_cell_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except OptionError as exc:
        print(f"error: invalid option: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    except BrokenPipeError:  # the reader (`| head`) stopped reading: not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
