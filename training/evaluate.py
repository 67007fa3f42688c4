"""Evaluation as the paper (Sec. 3.4): each method scores a fresh random sample of each test
scene's points, several runs with different samplings, precision pooled over the test set,
mean and standard deviation over runs. A method is a scorer: (scene, sample) -> scores."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from service.baseline import gripper_scores, suction_scores
from service.config import EndEffectorConfig
from service.pipeline import sample_indices
from training.cache import CachedScene
from training.metrics import Precision, mean_std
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
