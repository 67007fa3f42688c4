"""The paper's benchmark (`graspd-eval benchmark`), reproducible by one command. For each end
effector and test set: the non-learned baseline, the GCNs (their ONNX files through
onnxruntime, from their model cards) and the two-stream FCN (trained unless its run folder
already holds one, for a number of steps or a wall-time budget), with the same metric code.
The FCN is scored twice, each labelled: on its own pixels against its 2D annotations (the
paper's way; under whole-scene labels its pixels showing no part are bad), and read at the
points the GCN and the baseline rank, against the same per-point labels
(`training.eval.fcn_at_points`: the same candidates). Then OUT/gcn-vs-fcn.md with the tables,
the precision curves, example overlays and who wins by how much, next to the paper's claim."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from service.core.geometry import project, transform_points
from service.core.version import cpu_model
from service.grasping.inference import AffordanceModel
from service.grasping.model_card import ModelCard, load_card, pipeline_for
from service.perception.pipeline import PreprocessResult, preprocess
from service.serve.settings import ServerSettings
from training.data.dataset import SPLIT_NAMES, dataset_end_effectors, folders_by_split
from training.data.labelled_scene import LABEL_MODES, load_labelled_scene
from training.eval.charts import line_chart
from training.eval.evaluate import (
    baseline_method,
    card_method,
    evaluate_on_splits,
    hybrid_method,
)
from training.eval.fcn_at_points import fcn_point_method
from training.eval.precision import TOP_PERCENT
from training.fcn.train_fcn import (
    FcnConfig,
    evaluate_fcn,
    gripper_score_map,
    load_fcn,
    step_seconds,
    suction_scores,
    train_fcn,
)

PAPER_CLAIM = {
    ("suction", "test1"): "GCN ahead of FCN on top-1 by 1.8 points",
    ("gripper", "test1"): "GCN ahead of FCN on top-1 by 1.7 points",
    ("gripper", "test2"): "FCN generalizes better than the GCN",
    ("suction", "test2"): "(no separate claim)",
}


@dataclass(frozen=True)
class BenchmarkConfig:
    """One benchmark run (graspd-eval benchmark's flags say what each is and its default)."""

    data: Path
    gcn: list[Path]
    fcn: Path
    fcn_depth: int
    fcn_steps: tuple[int, int]
    fcn_budget_minutes: float | None
    runs: int
    points: int
    out: Path
    labels: str = "paper"
    """The labels of points and of the FCN's pixels (LABEL_MODES); a missing FCN is trained
    on them."""


FCN_PIXELS = "its pixels"
FCN_POINTS = "at the sampled points"
"""The FCN's two rows: scored on every pixel, and read at the points the others rank."""

REPORT = "gcn-vs-fcn"
"""Stem of the report's files: OUT/gcn-vs-fcn.md, .json and OUT/img/gcn-vs-fcn-*."""


def run_benchmark(args: BenchmarkConfig) -> Path:
    """Train the FCNs that are missing, score every method, write the report; its path."""
    end_effectors = dataset_end_effectors(args.data)
    by_split = folders_by_split(args.data)
    results: dict = {"hardware": cpu_model(), "methods": {}}
    cards = {path: load_card(path) for path in args.gcn}
    for effector, steps in zip(("suction", "gripper"), args.fcn_steps, strict=True):
        methods = results["methods"].setdefault(effector, {})
        run_dir = args.fcn / f"{effector}-r{args.fcn_depth}"
        if not (run_dir / "fcn.pt").exists():
            config = FcnConfig(
                effector=effector,
                depth=args.fcn_depth,
                steps=steps,
                budget_minutes=args.fcn_budget_minutes,
                labels=args.labels,
            )
            train_fcn(config, by_split["train"], run_dir)
        summary = json.loads((run_dir / "summary.json").read_text())
        training = {
            "steps": summary["steps"],
            "stopped": summary["stopped"],
            "budget_minutes": summary["config"]["budget_minutes"],
            "scale": summary["config"]["scale"],
            "labels": summary["config"].get("labels", "paper"),
            "wall_time_s": summary["wall_time_s"],
            "hardware": summary["hardware"],
            "sittings": len(summary.get("sittings", [None])),
            "command": fcn_command(args.data, run_dir, summary["config"]),
        }
        fcn = f"FCN ResNet-{args.fcn_depth}"
        methods[f"{fcn}, {FCN_PIXELS}"] = {
            "unit": f"pixels (all of its image; its 2D annotations, {args.labels} labels)",
            "training": training,
            **{s: evaluate_fcn(run_dir, by_split[s], args.labels) for s in SPLIT_NAMES},
        }
        mine = {path: card for path, card in cards.items() if card.effector == effector}
        preprocessing = next(iter(mine.values())).preprocessing if mine else None
        folders = [f for s in SPLIT_NAMES for f in by_split[s]]
        methods[f"{fcn}, {FCN_POINTS}"] = {
            "unit": f"points ({args.points} sampled, {args.runs} runs, its maps read at them)",
            "training": training,
            **evaluate_on_splits(
                args.data,
                fcn_point_method(run_dir, folders, preprocessing),
                list(SPLIT_NAMES),
                args.runs,
                args.points,
                labels=args.labels,
            ),
        }
        for path, card in mine.items():
            methods[f"GCN {card.variant}, {card.head}, {card.training.steps} steps"] = {
                "unit": f"points ({card.points} sampled, {card.evaluation.runs} runs, "
                "its ONNX file)",
                "training": {
                    "steps": card.training.steps,
                    "wall_time_s": card.training.wall_time_s,
                    "hardware": card.training.hardware,
                },
                **evaluate_on_splits(
                    args.data,
                    card_method(path),
                    list(SPLIT_NAMES),
                    card.evaluation.runs,
                    card.points,
                    labels=args.labels,
                ),
            }
            if ServerSettings.model_fields[f"{effector}_scorer"].default == "hybrid":
                name = f"hybrid: GCN {card.variant} x baseline, as the service scores by default"
                methods[name] = {
                    "unit": f"points ({card.points} sampled, {card.evaluation.runs} runs, "
                    "its ONNX file)",
                    "training": None,
                    **evaluate_on_splits(
                        args.data,
                        hybrid_method(path, end_effectors),
                        list(SPLIT_NAMES),
                        card.evaluation.runs,
                        card.points,
                        labels=args.labels,
                    ),
                }
        baseline = baseline_method(effector, end_effectors)
        methods["non-learned baseline"] = {
            "unit": f"points ({args.points} sampled, {args.runs} runs)",
            "training": None,
            **evaluate_on_splits(
                args.data, baseline, list(SPLIT_NAMES), args.runs, args.points, labels=args.labels
            ),
        }
    results["trunks"] = {
        effector: {
            depth: step_seconds(FcnConfig(effector=effector, depth=depth), by_split["train"])
            for depth in (18, 101)
        }
        for effector in ("suction", "gripper")
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"{REPORT}.json").write_text(json.dumps(results, indent=2) + "\n")
    images = args.out / "img"
    images.mkdir(exist_ok=True)
    write_plots(results, images)
    example = by_split["test1"][0]
    write_overlays(example, args.fcn, args.fcn_depth, args.gcn, images)
    path = args.out / f"{REPORT}.md"
    path.write_text(report(results, example.name, args))
    return path


def verdicts(results: dict) -> list[str]:
    """Per end effector and test set: which method leads on top-1 and by how much, and how the
    best GCN and the FCN compare, next to the paper's claim."""
    lines = []
    for effector, methods in results["methods"].items():
        for split in SPLIT_NAMES:
            top1 = {
                m: f[split]["top1"]["mean"]
                for m, f in methods.items()
                if f[split]["top1"]["mean"] is not None and np.isfinite(f[split]["top1"]["mean"])
            }
            empty = sorted(set(methods) - set(top1))
            text = f"- **{effector}, {SPLIT_NAMES[split]}**: "
            if empty:
                text += f"nothing counted for {', '.join(empty)}. "
            if len(top1) < 2:
                lines.append(text + "too few methods with a figure to compare.")
                continue
            ranked = sorted(top1, key=lambda m: -top1[m])
            best, second = ranked[0], ranked[1]
            gcn = max((m for m in top1 if m.startswith("GCN")), key=lambda m: top1[m], default=None)
            fcn = next((m for m in top1 if m.endswith(FCN_POINTS)), None)
            text += (
                f"{best} leads on top-1 with {top1[best]:.3f}, "
                f"{100 * (top1[best] - top1[second]):.1f} points ahead of {second}."
            )
            if gcn is not None and fcn is not None:
                gap = 100 * (top1[gcn] - top1[fcn])
                text += (
                    f" Best GCN vs FCN on the same points: {gap:+.1f} points. Paper: "
                    f"{PAPER_CLAIM[(effector, split)]}."
                )
            lines.append(text)
    return lines


def report(results: dict, example: str, args: BenchmarkConfig) -> str:
    lines = [
        "# The paper's benchmark: GCN vs FCN vs the non-learned baseline",
        "",
        f"Reproduce (from the repository's folder): `graspd-eval benchmark --data "
        f"{_relative(args.data)} --fcn {_relative(args.fcn)} --fcn-steps "
        f"{args.fcn_steps[0]} {args.fcn_steps[1]} "
        + (
            ""
            if args.fcn_budget_minutes is None
            else f"--fcn-budget-minutes {args.fcn_budget_minutes:g} "
        )
        + f"--fcn-depth {args.fcn_depth} --gcn "
        + " ".join(_relative(c) for c in args.gcn)
        + f" --runs {args.runs} --points {args.points} --labels {args.labels} --out "
        f"{_relative(args.out)}` (the FCN runs are reused when their folders exist; the GCNs "
        "are their cards' ONNX files, scored here). Labels: "
        f"**{args.labels}** ({LABEL_MODES[args.labels]}). Precision as the paper's Sec. 3.4: "
        "top-1 of each scene (each rotation for the gripper), top-1 % = the best ceil(1 % x N) "
        "points, ties broken in a seeded random order, pooled over the test set; one "
        "implementation (training.eval.precision) for pixels and points.",
        "",
        "## Who wins",
        "",
        *verdicts(results),
        "",
    ]
    fcn = {
        e: next(m for n, m in ms.items() if n.startswith("FCN"))
        for e, ms in results["methods"].items()
    }
    trunks = results["trunks"]
    lines += [
        "## How the runs were made, and where they depart from the paper",
        "",
        f"- Every method scored on this machine ({results['hardware']}, no GPU); each was "
        "trained where its row's hardware says. FCN: SGD, learning rate "
        "0.001 constant, momentum 0.99, batch 1 (suction) / 2 (gripper), neutral pixels at "
        "zero loss, as the paper; trained on "
        + " and ".join(f"{fcn[e]['training']['labels']} labels ({e})" for e in fcn)
        + f"; but {_trained(fcn['suction']['training'])} (suction) and "
        f"{_trained(fcn['gripper']['training'])} (gripper) instead of 5000 and 20000 steps. "
        "Trained by "
        + " and ".join(f"`{fcn[e]['training']['command']}`" for e in ("suction", "gripper"))
        + " (the same command resumes a stopped run; its budget counts the training time of "
        "all its sittings, "
        + " and ".join(f"{fcn[e]['training']['sittings']} here for {e}" for e in fcn)
        + "). Their last weights are scored: no validation chose them, where each GCN's card "
        "names the step its val split chose.",
        "- The FCN twice: *its pixels* scores every pixel of its own input against its 2D "
        "annotations (the paper's way; under whole-scene labels, pixels that show no part "
        "are bad); *at the sampled points* "
        "reads its score maps at the very points the GCN and the baseline rank (suction: the "
        "pixel each point projects to in the camera image, where the depth agrees; gripper: "
        "the point's pixel of the annotation heightmap, each angle's map turned back), "
        "scored against the same per-point labels. The verdicts compare the GCN with the "
        "second: the same candidates, the same labels.",
        f"- Trunks: ResNet-{args.fcn_depth} in plain torch (torchvision would need torch "
        "2.14.1, a 5.5 GB CUDA build, beside the 2.13.0 CPU wheel the GCNs use), initialized "
        "from scratch (He init): no pretrained weights can be downloaded here, while Zeng et "
        "al. start from ImageNet. One training step, measured here (batch loading included): "
        + "; ".join(
            f"{e} ResNet-18 {t[18]:.2f} s, ResNet-101 {t[101]:.2f} s ({t[101] / t[18]:.1f}x)"
            for e, t in trunks.items()
        )
        + ". The smaller trunk's accuracy was not compared with the large one's at equal steps.",
        f"- Suction FCN input at {fcn['suction']['training'].get('scale', 0.5):g} of the camera "
        "resolution (the score map is upsampled to the full image for evaluation, against the "
        "full-resolution mask).",
        "- Gripper FCN input: the annotation heightmap (2 mm per pixel, in the bin frame the "
        "annotation was made in), padded to a square and turned to each of the 16 angles; "
        "labels are the pixels within each line's length of its centre, the GCN's rule. The "
        "GCN reads the service's own preprocessing, with the bin localized.",
        "- The FCN is deterministic: one evaluation run (std 0). The GCNs are scored here too, "
        "their ONNX files through onnxruntime on the preprocessing their cards pin, with their "
        "cards' number of samplings and this report's labels (graspd-export's figures in a "
        "card come from the same scoring, on the labels the card names).",
        "",
    ]
    for effector, methods in results["methods"].items():
        lines += [
            f"## {effector}",
            "",
            "| method | unit | Test 1 top-1 | Test 1 top-1 % | Test 2 top-1 | Test 2 top-1 % "
            "| training steps | training wall time | hardware |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for name, m in methods.items():
            t = m["training"]
            cells = [_pm(m[s][key]) for s in SPLIT_NAMES for key in ("top1", "top1_percent")]
            train = ["-", "-", "-"] if t is None else [
                str(t["steps"]), f"{t['wall_time_s'] / 60:.1f} min", t["hardware"]
            ]  # fmt: skip
            lines.append(f"| {name} | {m['unit']} | " + " | ".join(cells + train) + " |")
        lines += [
            "",
            f"![precision curves, {effector}, Test 1](img/{REPORT}-{effector}-test1.png)",
            f"![precision curves, {effector}, Test 2](img/{REPORT}-{effector}-test2.png)",
            "",
            f"![example, {effector}](img/{REPORT}-{effector}-example.jpg)",
            "",
            f"*Scene {example} (Test 1): FCN probability of a good grasp (left, bright = high) and "
            f"the GCN's scores on the sampled points (right).*",
            "",
        ]
    return "\n".join(lines)


def write_plots(results: dict, folder: Path) -> None:
    """gcn-vs-fcn-EFFECTOR-SPLIT.png: precision of the best p %, every method (the paper's
    Figs. 11, 13, 16 and 18)."""
    for effector, methods in results["methods"].items():
        for split, title in SPLIT_NAMES.items():
            series = {
                name: (list(TOP_PERCENT), [m[split]["curve"][str(p)]["mean"] for p in TOP_PERCENT])
                for name, m in methods.items()
            }
            chart = line_chart(
                series,
                f"{effector}, {title}: precision of the best p %",
                "best p % of each scene's pixels (FCN) or points (GCN, baseline)",
                "precision",
                (760, 480),
            )
            Image.fromarray(chart).save(folder / f"{REPORT}-{effector}-{split}.png")


def write_overlays(folder: Path, fcn: Path, depth: int, cards: list[Path], out: Path) -> None:
    """Side by side on one Test 1 scene: the FCN's score map and the GCN's point scores."""
    labelled = load_labelled_scene(folder)
    first_card: dict[str, tuple[Path, ModelCard]] = {}
    for path in cards:
        card = load_card(path)
        first_card.setdefault(card.effector, (path, card))
    preprocessed: dict[str, PreprocessResult] = {}  # by pipeline: both cards usually share one
    for effector in ("suction", "gripper"):
        config, model = load_fcn(fcn / f"{effector}-r{depth}")
        if effector == "suction":
            view = labelled.scene.views[0]
            scores, _ = suction_scores(model, folder, config.scale)
            base = view.color.astype(np.float32)
        else:
            grid = labelled.spec.gripper.grid
            image = Image.open(folder / labelled.spec.gripper.image).convert("RGB")
            base = np.asarray(image, np.float32)
            scores = gripper_score_map(model, folder)
        heat = _heat(base, scores)
        right = base.copy() * 0.5
        if effector in first_card:
            card_path, card = first_card[effector]
            network = AffordanceModel.from_card(card, card_path.parent)
            pipeline = pipeline_for({effector: card})
            key = pipeline.model_dump_json()
            if key not in preprocessed:
                preprocessed[key] = preprocess(labelled.scene, pipeline)
            result = preprocessed[key]
            i = result.sample
            s = network.scores(result.points_bin[i], result.colors[i], result.normals_bin[i])
            s = s if s.ndim == 1 else s.max(axis=0)
            if effector == "suction":
                world = transform_points(result.T_world_bin, result.points_bin[i].astype(float))
                uv, _ = project(view.K, view.T_world_camera, world)
            else:
                uv = grid.to_pixel(result.points_bin[i][:, :2].astype(float))
            _dots(right, uv, s)
        Image.fromarray(np.concatenate([heat, right], axis=1).astype(np.uint8)).save(
            out / f"{REPORT}-{effector}-example.jpg", quality=88
        )


def _heat(base: np.ndarray, scores: np.ndarray) -> np.ndarray:
    s = np.clip(scores, 0, 1)[..., None]
    hot = np.stack([255 * s[..., 0], 255 * s[..., 0] ** 2, 40 * np.ones_like(s[..., 0])], -1)
    return 0.4 * base + 0.6 * hot


def _dots(image: np.ndarray, uv: np.ndarray, scores: np.ndarray) -> None:
    h, w = image.shape[:2]
    for (u, v), s in zip(np.rint(uv).astype(int), np.clip(scores, 0, 1), strict=True):
        if 1 <= u < w - 1 and 1 <= v < h - 1:
            image[v - 1 : v + 2, u - 1 : u + 2] = [255 * s, 255 * s**2, 40]


def fcn_command(data: Path, run_dir: Path, config: dict) -> str:
    """The graspd-train-fcn command that trains (or resumes) the FCN of `run_dir` as `config`
    (its summary's) was trained."""
    words = [
        f"graspd-train-fcn {config['effector']} --data {_relative(data)} --out "
        f"{_relative(run_dir)} --depth {config['depth']} --steps {config['steps']}"
    ]
    if config.get("budget_minutes") is not None:
        words.append(f"--budget-minutes {config['budget_minutes']:g}")
    words.append(f"--labels {config.get('labels', 'paper')}")
    if config["effector"] == "suction":
        words.append(f"--scale {config['scale']:g}")
    if config.get("threads"):
        words.append(f"--threads {config['threads']}")
    return " ".join(words)


def _trained(training: dict) -> str:
    """How long an FCN trained: its steps, and the budget that stopped it."""
    text = f"{training['steps']} steps"
    if training["stopped"] == "budget":
        text += f" (stopped by its {training['budget_minutes']:g}-minute budget)"
    return text


def _pm(stat: dict) -> str:
    if stat["mean"] is None or not np.isfinite(stat["mean"]):
        return "n/a"
    return f"{stat['mean']:.3f} ± {stat['std']:.3f}"


def _relative(path: Path) -> str:
    """A path as the command was given it, relative to the current folder where it can be, so
    that the report's command works on another machine."""
    return os.path.relpath(path) if path.is_absolute() else str(path)
