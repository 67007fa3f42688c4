"""`graspd-data`: make, look at and count annotated bin-picking datasets."""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
from PIL import Image

from service.core.errors import EXIT_REFUSED, GraspdError
from training.cli.workers import add_workers_option


def _generate(args: argparse.Namespace) -> int:
    if importlib.util.find_spec("mujoco") is None:
        raise GraspdError(
            "generating scenes needs the MuJoCo physics engine, the training package's data "
            "extra: pip install './training[data]'"
        )
    from training.data.generate import GeneratorConfig, generate

    totals = generate(args.out, args.scenes, args.parts, args.seed, GeneratorConfig(), args.workers)
    made = int(totals["generated"])
    print(f"{made} scenes generated into {args.out / 'scenes'} in {totals['wall_s']:.1f} s")
    if made:
        stages = ", ".join(
            f"{k.removesuffix('_s')} {totals[k] / made:.2f} s"
            for k in ("physics_s", "render_s", "annotate_s", "write_s")
        )
        print(f"per scene (one core): {stages}")
    return 0


def _show(args: argparse.Namespace) -> int:
    from service.core.config import PipelineConfig
    from service.perception.pipeline import preprocess
    from training.data.labelled_scene import load_labelled_scene, point_labels
    from training.data.labels_3d import lines_to_pixels
    from training.data.pictures import (
        gripper_overlay,
        gripper_rotations_sheet,
        points_top_view,
        suction_overlay,
    )

    labelled = load_labelled_scene(args.scene)
    args.out.mkdir(parents=True, exist_ok=True)
    written = []
    for view, mask in labelled.suction_masks.items():
        name = args.out / f"suction-2d-view{view}.png"
        Image.fromarray(suction_overlay(labelled.scene.views[view].color, mask)).save(name)
        written.append(name)
    g = labelled.spec.gripper
    if g:
        image = np.asarray(Image.open(args.scene / g.image).convert("RGB"))
        drawn = lines_to_pixels(labelled.gripper_lines, g.grid)
        name = args.out / "gripper-2d.png"
        Image.fromarray(gripper_overlay(image, drawn)).save(name)
        written.append(name)
    result = preprocess(labelled.scene, PipelineConfig(seed=args.seed))
    per_point = point_labels(labelled, result)
    suction, gripper = per_point.suction, per_point.gripper
    if suction is not None:
        name = args.out / "suction-3d.png"
        Image.fromarray(points_top_view(result.points_bin, suction, result.bin_size_m)).save(name)
        written.append(name)
    if gripper is not None:
        name = args.out / "gripper-3d.png"
        sheet = gripper_rotations_sheet(result.points_bin, gripper, result.bin_size_m)
        Image.fromarray(sheet).save(name)
        written.append(name)
    for name in written:
        print(name)
    return 0


def _stats(args: argparse.Namespace) -> int:
    from training.data.stats import dataset_stats, format_stats

    stats = dataset_stats(args.dir)
    print(json.dumps(stats, indent=2) if args.json else format_stats(stats))
    return 0


def _parts(args: argparse.Namespace) -> int:
    from training.data.pictures import contact_sheet
    from training.sim.parts import catalogue

    Image.fromarray(contact_sheet(catalogue())).save(args.out)
    print(args.out)
    return 0


def _heightmap(args: argparse.Namespace) -> int:
    from service.core.config import PipelineConfig
    from service.core.scene import SCENE_FILE, load_scene, parse_scene_spec
    from service.perception.heightmap import HeightmapGrid
    from service.perception.pipeline import preprocess
    from training.data.labelled_scene import (
        LABELS_FILE,
        user_labels_spec,
        write_heightmap_images,
        write_labels,
    )

    scene = load_scene(args.scene)
    spec = parse_scene_spec((args.scene / SCENE_FILE).read_bytes())
    result = preprocess(scene, PipelineConfig())
    L, W, H = result.bin_size_m
    grid = HeightmapGrid(L, W, args.resolution)
    write_heightmap_images(args.scene, scene, result.T_world_bin, grid)
    colors = [v.color for v in spec.views]
    labels = user_labels_spec(colors, result.T_world_bin, (L, W, H), args.resolution)
    if (args.scene / LABELS_FILE).exists() and not args.force:
        raise GraspdError(f"{args.scene / LABELS_FILE} exists; --force replaces it")
    write_labels(args.scene, labels)
    print(
        f"wrote {args.scene / 'heightmap.png'} ({grid.shape[1]}x{grid.shape[0]} px, "
        f"{args.resolution * 1000:g} mm each) and {args.scene / LABELS_FILE}.\n"
        f"Annotate suction on the colour image(s) with Pixel Annotation Tool (labels 'good', "
        f"'bad'; it saves *_mask.png and config.json here) and gripper grasps on heightmap.png "
        f"with VGG Image Annotator (polylines, region attribute 'grasp' = good|bad; export JSON "
        f"as gripper_via.json here)."
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspd-data",
        description="Annotated bin-picking datasets: simulated scenes (MuJoCo physics, ray-cast "
        "structured-light camera, automatic suction and gripper labels) and users' own scenes "
        "annotated with Pixel Annotation Tool and VGG Image Annotator.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    gen = sub.add_parser(
        "generate",
        help="simulate and annotate scenes",
        description="Generate annotated scenes into DIR/scenes and record them in "
        "DIR/manifest.json. Known-part scenes are split into train, val and test1 by seed; "
        "novel-part scenes are test2; calibration-part scenes (other families, for the pick "
        "rates of `graspd-eval calibrate`) are the calibration split. Interrupted runs "
        "resume where they stopped; the same seed gives identical files. The paper's sizes: "
        "--scenes 540 --parts known, then --scenes 100 --parts novel into the same DIR "
        "(and --scenes 100 --parts calibration for the pick rates).",
    )
    gen.add_argument("--out", type=Path, required=True, help="dataset folder")
    gen.add_argument("--scenes", type=int, required=True, help="number of scenes of this set")
    gen.add_argument(
        "--parts",
        choices=["known", "novel", "calibration"],
        default="known",
        help="part set (default known)",
    )
    gen.add_argument("--seed", type=int, default=0, help="base seed of the set (default 0)")
    add_workers_option(gen, "generating")
    gen.set_defaults(func=_generate)

    show = sub.add_parser(
        "show",
        help="draw a labelled scene's annotations",
        description="Overlay PNGs: suction classes on the image (good green, bad red), gripper "
        "lines on the heightmap (good green, bad blue, with their angle index), and the 3D labels "
        "after preprocessing: suction points and the 16 rotated gripper clouds (good green, "
        "bad blue, neutral pink).",
    )
    show.add_argument("scene", type=Path, help="labelled scene folder")
    show.add_argument("--out", type=Path, required=True, help="folder for the PNGs")
    show.add_argument("--seed", type=int, default=0, help="point sampling seed (default 0)")
    show.set_defaults(func=_show)

    stats = sub.add_parser(
        "stats",
        help="count scenes, parts and labels",
        description="Scene count per split, parts per scene, suction label "
        "fractions and gripper lines per scene, read from the label files.",
    )
    stats.add_argument(
        "dir", type=Path, help="dataset folder (with manifest.json) or scene folders"
    )
    stats.add_argument("--json", action="store_true", help="print JSON")
    stats.set_defaults(func=_stats)

    parts = sub.add_parser("parts", help="contact sheet of the part catalogue")
    parts.add_argument(
        "--out", type=Path, default=Path("parts.png"), help="PNG (default parts.png)"
    )
    parts.set_defaults(func=_parts)

    hm = sub.add_parser(
        "heightmap",
        help="prepare a user's scene for annotation",
        description="Localize the bin in a scene folder, write the bin-frame heightmap image to "
        "draw gripper lines on and a labels.json naming the files the annotation tools save.",
    )
    hm.add_argument("scene", type=Path, help="scene folder (format v1)")
    hm.add_argument("--resolution", type=float, default=0.002, help="metres per pixel (0.002)")
    hm.add_argument("--force", action="store_true", help="replace an existing labels.json")
    hm.set_defaults(func=_heightmap)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "func", None) is _generate and args.scenes < 1:
        print("graspd-data: --scenes must be at least 1", file=sys.stderr)
        return EXIT_REFUSED
    try:
        return args.func(args)
    except (GraspdError, ValueError) as exc:
        print(f"graspd-data: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    except KeyboardInterrupt:
        print("\ngraspd-data: interrupted; run the same command again to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
