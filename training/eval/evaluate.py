"""Evaluation as the paper (Sec. 3.4): each method scores a fresh random sample of each test
scene's points, several runs with different samplings, precision pooled over the test set,
mean and standard deviation over runs. A method is a scorer, (scene, sample) -> scores, and
the preprocessing its scenes are cached with (a network's own, from its run or card)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from service.core.config import EndEffectorConfig, PipelineConfig, PreprocessConfig
from service.core.errors import GraspdError
from service.grasping.baseline import gripper_scores, hybrid_scores, suction_scores
from service.grasping.inference import AffordanceModel, network_input
from service.grasping.model_card import load_card
from service.perception.pipeline import sample_indices
from training.data.cache import CachedScene, cached_scenes
from training.data.dataset import folders_by_split
from training.data.labelled_scene import LabelMode
from training.eval.precision import Precision, mean_std
from training.gcn.train_config import GripperLabels
from training.progress import Progress

Scorer = Callable[[CachedScene, np.ndarray], np.ndarray]
"""Suction: (M,) scores of the sampled points; gripper: (16, M)."""


@dataclass(frozen=True)
class Method:
    """One way of scoring an end effector's points, and the preprocessing it reads."""

    effector: str
    scorer: Scorer
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)


def baseline_method(effector: str, end_effectors: EndEffectorConfig) -> Method:
    """The non-learned scorer of the service (flatness / height peak with clearance)."""
    if effector == "suction":
        return Method(
            effector,
            lambda s, idx: suction_scores(s.points_bin, s.normals_bin, idx, end_effectors.suction),
        )
    return Method(
        effector,
        lambda s, idx: gripper_scores(s.points_bin, idx, s.bin_size_m, end_effectors.gripper),
    )


def run_method(run: Path) -> Method:
    """A training run folder's network in torch (its best validated weights, when it has
    them): `model_method` of the run's model."""
    from training.gcn.train_gcn import load_model

    return model_method(*load_model(run))


def model_method(model, config) -> Method:
    """A torch DeepGCN and its TrainConfig: the function its ONNX export computes
    (`training.gcn.onnx_export.Affordance`, which puts the model in eval mode), on the
    service's network input and the run's preprocessing. The paper variant's 16 gripper
    rotations go 4 at a time (their feature-space distances are 16 x N x N)."""
    import torch

    from service.grasping.inference import default_features
    from training.gcn.onnx_export import Affordance

    network = Affordance(model)
    features = default_features(config.effector)

    def score(scene: CachedScene, sample: np.ndarray) -> np.ndarray:
        cloud = scene.points_bin[sample], scene.colors[sample], scene.normals_bin[sample]
        x = torch.from_numpy(network_input(config.effector, config.head, features, *cloud))
        with torch.no_grad():
            if config.variant == "paper" and len(x) > 1:
                out = torch.cat([network(chunk) for chunk in x.split(4)])
            else:
                out = network(x)
        return out[0].numpy() if config.effector == "suction" else out.numpy()

    return Method(config.effector, score, config.preprocess)


def onnx_method(model: AffordanceModel, preprocess: PreprocessConfig) -> Method:
    """A shipped network through onnxruntime, exactly as the service runs it."""
    return Method(
        model.effector,
        lambda s, idx: model.scores(s.points_bin[idx], s.colors[idx], s.normals_bin[idx]),
        preprocess,
    )


def card_method(card_path: Path) -> Method:
    """A shipped network from its model card (checked against its ONNX file's sha256),
    through onnxruntime on the preprocessing the card pins."""
    card = load_card(card_path)
    model = AffordanceModel.from_card(card, card_path.parent)
    return onnx_method(model, card.preprocessing)


def hybrid_method(card_path: Path, end_effectors: EndEffectorConfig) -> Method:
    """A shipped network's scores times its end effector's baseline's, on the card's
    preprocessing: the service's `hybrid` scorer (service.grasping.baseline.hybrid_scores)."""
    network = card_method(card_path)
    baseline = baseline_method(network.effector, end_effectors)
    return Method(
        network.effector,
        lambda s, idx: hybrid_scores(network.scorer(s, idx), baseline.scorer(s, idx)),
        network.preprocess,
    )


def evaluate(
    scenes: list[CachedScene],
    effector: str,
    scorer: Scorer,
    runs: int,
    num_points: int,
) -> dict:
    """Precision figures (mean +- std over `runs` samplings) of one method on one test set."""
    summaries = []
    progress = Progress(runs * len(scenes), f"{effector} scenes scored")
    for run in range(runs):
        precision = Precision(seed=run)
        for i, scene in enumerate(scenes):
            progress.step()
            labels = scene.suction if effector == "suction" else scene.gripper
            if labels is None:
                continue
            seed = int(np.random.SeedSequence([run, i]).generate_state(1)[0])
            sample, _ = sample_indices(len(scene.points_bin), num_points, seed)
            scores = scorer(scene, sample)
            off = None if scene.off_part is None else scene.off_part[sample]
            if effector == "suction":
                precision.add(scores, labels[sample], off)
            else:
                for k in range(labels.shape[0]):
                    precision.add(scores[k], labels[k, sample], off)
        summaries.append(precision.summary())
    progress.close()
    return mean_std(summaries)


def evaluate_on_splits(
    data: Path,
    method: Method,
    splits: list[str],
    runs: int,
    num_points: int,
    workers: int = 1,
    labels: LabelMode = "scene",
    gripper_labels: GripperLabels = "lines",
) -> dict[str, dict]:
    """`evaluate` of a method on each split of a dataset folder against `labels` (and, for
    the gripper, the lines or the dense labels), its scenes preprocessed (once, cached under
    DATA/cache) with the method's preprocessing; each with its seconds and the label mode."""
    by_split = folders_by_split(data)
    figures = {}
    for split in splits:
        if not by_split.get(split):
            raise GraspdError(f"{data}: no {split} scenes")
        pipeline = PipelineConfig(preprocess=method.preprocess)
        scenes = cached_scenes(by_split[split], data / "cache", pipeline, workers, labels)
        if method.effector == "gripper" and gripper_labels == "dense":
            scenes = [with_dense_gripper_labels(scene) for scene in scenes]
        start = time.perf_counter()
        figures[split] = evaluate(scenes, method.effector, method.scorer, runs, num_points)
        figures[split]["seconds"] = time.perf_counter() - start
        figures[split]["labels"] = labels
    return figures


def with_dense_gripper_labels(scene: CachedScene) -> CachedScene:
    """The scene scored against its dense gripper labels (a generated scene's)."""
    if scene.gripper_dense is None:
        raise GraspdError(f"{scene.name}: no dense gripper labels (not a generated scene)")
    return replace(scene, gripper=scene.gripper_dense)
