"""A shipped network written again by today's exporter: its weights read back from its own
ONNX file (no training run needed), exported, stored as float16 as before, and kept only when
onnxruntime gives the same probabilities as the file it replaces on the bundled sample and on
seeded random clouds. The card's evaluation stays (the same function); its file pin changes.
For graph changes that are exact rewrites (a faster gather, a max in place of a min), so the
shipped figures hold without re-scoring."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
import onnx
import torch
from onnx import numpy_helper

from service.core.errors import GraspdError
from service.grasping.inference import AffordanceModel
from service.grasping.model_card import ModelCard, load_card, onnx_file
from training.gcn.deepgcn import DeepGCN, gripper_model, suction_model
from training.gcn.onnx_export import OPSET, export, store_half

REGRAPH_TOLERANCE = 1e-5
"""Largest difference in a probability the rewritten file may give against the old one: a
rewrite is exact up to float32 summation order; anything larger is a different function."""
CHECK_CLOUDS = 3
"""Seeded random clouds compared besides the bundled sample."""
WEIGHT_PREFIX = "model."
"""The exporter's names for the network's weights (its wrapper holds the network as `model`)."""


def weights_from_onnx(path: Path, model: DeepGCN) -> dict[str, torch.Tensor]:
    """`model`'s state dict read from an ONNX file it was exported to: the weights stored under
    their own names (float16 copies cast back to float32), and those the exporter folded, found
    by the module in the name of the node that reads them: a MatMul's transposed weight, and
    each EdgeConv's BatchNorm as the scale and shift it folded to (mean 0 and variance 1 - eps
    give back exactly that scale and shift); a bias reshaped for the channels-first fusion, by
    the stored weight whose product it is added to. GraspdError naming what is missing when
    the file does not hold every weight."""
    graph = onnx.load(str(path)).graph
    arrays = {
        init.name.removesuffix(".float16"): numpy_helper.to_array(init).astype(np.float32)
        for init in graph.initializer
    }
    state = {
        n.removeprefix(WEIGHT_PREFIX): a for n, a in arrays.items() if n.startswith(WEIGHT_PREFIX)
    }
    casts = {node.output[0]: node.input[0] for node in graph.node if node.op_type == "Cast"}
    folded = {n: a for n, a in arrays.items() if not n.startswith(WEIGHT_PREFIX)}
    weighted = {
        node.output[0]: weight
        for node in graph.node
        if node.op_type == "MatMul"
        for weight in (casts.get(i, i).removesuffix(".float16") for i in node.input)
        if weight.startswith(WEIGHT_PREFIX)
    }
    for node in graph.node:
        module = node.name.split("/")[-2] if node.name.count("/") >= 3 else ""
        for name in node.input:
            name = casts.get(name, name).removesuffix(".float16")
            if node.op_type == "Add" and name in folded and node.input[0] in weighted:
                linear = weighted[node.input[0]].removeprefix(WEIGHT_PREFIX)
                state[linear.removesuffix(".weight") + ".bias"] = folded[name].reshape(-1)
                continue
            if name not in folded or not module:
                continue
            if node.op_type == "MatMul":
                state[f"{module}.weight"] = folded[name].T
            elif node.op_type == "GreaterOrEqual":
                state[f"{module}.norm.weight"] = folded[name]
            elif node.op_type == "Add":
                state[f"{module}.norm.bias"] = folded[name]
    modules = dict(model.named_modules())
    for key in list(state):
        norm = key.removesuffix(".weight")
        if key.endswith(".norm.weight") and f"{norm}.running_mean" not in state:
            state[f"{norm}.running_mean"] = np.zeros_like(state[key])
            state[f"{norm}.running_var"] = np.full_like(state[key], 1.0 - modules[norm].eps)
    wanted = [k for k in model.state_dict() if not k.endswith("num_batches_tracked")]
    missing = [k for k in wanted if k not in state]
    if missing:
        raise GraspdError(f"{path}: no weights for {', '.join(missing[:5])}: not regraphable")
    return {k: torch.from_numpy(np.ascontiguousarray(state[k])) for k in wanted}


def network_of(card: ModelCard) -> DeepGCN:
    """An untrained network of the card's effector, variant and head."""
    if card.effector == "suction":
        return suction_model(card.variant)
    return gripper_model(card.variant, card.head)


def check_clouds(card: ModelCard) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(points_bin, colors, normals_bin) of the bundled sample through the card's pipeline,
    then CHECK_CLOUDS seeded random clouds of the card's point count."""
    from service.client import load_request
    from service.core.scene import sample_scene_dir
    from service.grasping.detector import scene_from_request
    from service.grasping.model_card import pipeline_for
    from service.perception.pipeline import preprocess

    result = preprocess(
        scene_from_request(load_request(sample_scene_dir())), pipeline_for({card.effector: card})
    )
    i = result.sample
    clouds = [(result.points_bin[i], result.colors[i], result.normals_bin[i])]
    rng = np.random.default_rng(0)
    return clouds + [random_cloud(rng, card.points) for _ in range(CHECK_CLOUDS)]


def random_cloud(
    rng: np.random.Generator, points: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points_bin, colors, normals_bin) of `points` random points in a 0.6 x 0.4 x 0.2 m bin,
    random colours and unit normals: a network input whose cost is a real scene's."""
    normals = rng.normal(size=(points, 3))
    return (
        rng.uniform([-0.3, -0.2, 0.0], [0.3, 0.2, 0.2], (points, 3)),
        rng.uniform(0, 1, (points, 3)),
        normals / np.linalg.norm(normals, axis=1, keepdims=True),
    )


def regraph(card_path: Path) -> tuple[ModelCard, float]:
    """Rewrite the card's ONNX file (and, for the fast variant, the neighbour ranking beside
    it) with today's exporter; the new card and the largest probability difference found.
    Leaves the files as they were when it exceeds REGRAPH_TOLERANCE."""
    card = load_card(card_path, graph_pinned=False)
    folder = card_path.parent
    old_path = folder / card.onnx.file
    model = network_of(card)
    model.load_state_dict(weights_from_onnx(old_path, model), strict=False)
    with tempfile.TemporaryDirectory() as tmp:
        new_path = store_half(export(model.eval(), card.effector, Path(tmp) / card.onnx.file))
        new = AffordanceModel(new_path, card.effector, card.head, card.features)
        # the old file fed by the new ranking: an earlier exporter's ranking graph (TopK) is
        # not one the service loads, and both rank the same lists
        old = AffordanceModel(
            old_path, card.effector, card.head, card.features, graph_path=new.graph_path
        )
        worst = max(
            float(np.abs(old.scores(*cloud) - new.scores(*cloud)).max())
            for cloud in check_clouds(card)
        )
        if not worst <= REGRAPH_TOLERANCE:
            raise GraspdError(
                f"{old_path}: the rewritten graph gives probabilities up to {worst:.2e} away "
                f"from the shipped file's (tolerance {REGRAPH_TOLERANCE:g}): not the same "
                "function, kept the shipped file"
            )
        shutil.copyfile(new_path, old_path)
        graph = None
        if new.graph_path is not None:
            graph = folder / new.graph_path.name
            shutil.copyfile(new.graph_path, graph)
    update = {
        "onnx": onnx_file(old_path, OPSET),
        "graph": onnx_file(graph, OPSET) if graph is not None else None,
    }
    card = card.model_copy(update=update)
    card_path.write_text(card.model_dump_json(indent=2) + "\n")
    return card, worst
