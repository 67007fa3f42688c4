"""Fingerprints of what the shipped models make of the bundled sample scene: sha256 of the
networks' and the baseline's scores (the pipeline built from the cards) and of the service's
whole answer (timings and request id left out), with both gripper policies. Two trees that
print the same lines score bit-identically; run it before and after a change that should not
change behaviour:

    python benchmarks/score_fingerprint.py [--models models]

The normals and the bin pose are not fingerprinted: the multi-threaded ICP makes them differ
run to run in the last bits (about 1e-13 and 1e-16), which the float32 network input rounds
away.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np

from service.client import load_request
from service.core.config import EndEffectorConfig
from service.core.scene import load_scene, sample_scene_dir
from service.grasping.baseline import gripper_scores, suction_scores
from service.grasping.detector import Detector
from service.grasping.inference import AffordanceModel
from service.grasping.model_card import find_cards, pipeline_for
from service.perception.pipeline import preprocess


def digest(value: np.ndarray | str) -> str:
    data = value.encode() if isinstance(value, str) else np.ascontiguousarray(value).tobytes()
    return hashlib.sha256(data).hexdigest()[:16]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--models", type=Path, default=Path("models"))
    args = parser.parse_args()
    cards = find_cards(args.models)
    result = preprocess(load_scene(sample_scene_dir()), pipeline_for(cards))
    i = result.sample
    cloud = result.points_bin[i], result.colors[i], result.normals_bin[i]
    rows = {"sample": digest(i), "points_bin": digest(result.points_bin)}
    for effector, card in sorted(cards.items()):
        rows[f"{effector} network"] = digest(
            AffordanceModel.from_card(card, args.models).scores(*cloud)
        )
    effectors = EndEffectorConfig()
    rows["suction baseline"] = digest(
        suction_scores(result.points_bin, result.normals_bin, i, effectors.suction)
    )
    rows["gripper baseline"] = digest(
        gripper_scores(result.points_bin, i, result.bin_size_m, effectors.gripper)
    )
    for policy in ("auto", "baseline"):
        detector = Detector(args.models, {"suction": "auto", "gripper": policy})
        answer = detector.detect(load_request(sample_scene_dir())).model_dump(mode="json")
        for varying in ("timings_ms", "request_id"):
            answer.pop(varying)
        rows[f"response, gripper {policy}"] = digest(json.dumps(answer, sort_keys=True))
    for name, value in rows.items():
        print(f"{name:26s} {value}")


if __name__ == "__main__":
    main()
