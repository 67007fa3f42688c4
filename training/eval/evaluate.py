"""Evaluation as the paper (Sec. 3.4): each method scores a fresh random sample of each test
scene's points, several runs with different samplings, precision pooled over the test set,
mean and standard deviation over runs. A method is a scorer: (scene, sample) -> scores."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from service.core.config import EndEffectorConfig
from service.grasping.baseline import gripper_scores, suction_scores
from service.grasping.inference import AffordanceModel, network_input
from service.perception.pipeline import sample_indices
from training.data.cache import CachedScene
from training.eval.precision import Precision, mean_std
from training.progress import Progress

Scorer = Callable[[CachedScene, np.ndarray], np.ndarray]
"""Suction: (M,) scores of the sampled points; gripper: (16, M)."""


def baseline_scorer(effector: str, end_effectors: EndEffectorConfig) -> Scorer:
    """The non-learned scorer of the service (flatness / height peak with clearance)."""
    if effector == "suction":
        return lambda s, idx: suction_scores(
            s.points_bin, s.normals_bin, idx, end_effectors.suction
        )
    return lambda s, idx: gripper_scores(s.points_bin, idx, s.bin_size_m, end_effectors.gripper)


def evaluate(
    scenes: list[CachedScene],
    effector: str,
    scorer: Scorer,
    runs: int = 5,
    num_points: int = 8192,
) -> dict:
    """Precision figures (mean +- std over `runs` samplings) of one method on one test set."""
    summaries = []
    progress = Progress(runs * len(scenes), f"{effector} scenes scored")
    for run in range(runs):
        precision = Precision()
        for i, scene in enumerate(scenes):
            progress.step()
            labels = scene.suction if effector == "suction" else scene.gripper
            if labels is None:
                continue
            seed = int(np.random.SeedSequence([run, i]).generate_state(1)[0])
            sample, _ = sample_indices(len(scene.points_bin), num_points, seed)
            scores = scorer(scene, sample)
            if effector == "suction":
                precision.add(scores, labels[sample])
            else:
                for k in range(labels.shape[0]):
                    precision.add(scores[k], labels[k, sample])
        summaries.append(precision.summary())
    progress.close()
    return mean_std(summaries)


def model_scorer(run: Path) -> tuple[str, Scorer]:
    """The end effector of a training run folder and a scorer from its network in torch: the
    function its ONNX export computes (`training.gcn.onnx_export.Affordance`), on the
    service's network input. The paper variant's 16 gripper rotations go 4 at a time (their
    feature-space distances are 16 x N x N)."""
    import torch

    from training.gcn.onnx_export import Affordance
    from training.gcn.train_gcn import load_model

    model, config = load_model(run)
    network = Affordance(model, share_graph=config.effector == "gripper")

    def score(scene: CachedScene, sample: np.ndarray) -> np.ndarray:
        cloud = scene.points_bin[sample], scene.colors[sample], scene.normals_bin[sample]
        x = torch.from_numpy(network_input(config.effector, config.head, *cloud))
        with torch.no_grad():
            if config.variant == "paper" and len(x) > 1:
                out = torch.cat([network(chunk) for chunk in x.split(4)])
            else:
                out = network(x)
        return out[0].numpy() if config.effector == "suction" else out.numpy()

    return config.effector, score


def onnx_scorer(model: AffordanceModel) -> Scorer:
    """A shipped network through onnxruntime, exactly as the service runs it."""
    return lambda s, idx: model.scores(s.points_bin[idx], s.colors[idx], s.normals_bin[idx])
