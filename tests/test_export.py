"""ONNX export: onnxruntime gives what torch gives, at any point count; a shipped file
rewritten by today's exporter gives what it gave."""

import shutil
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

import training.gcn.regraph as regraph_module
from service.core.errors import GraspdError
from service.grasping.model_card import load_card
from service.grasping.neighbour_graph import (
    NEIGHBOURS_FILE,
    NEIGHBOURS_INPUT,
    NeighbourGraph,
    nearest_sorted,
)
from training.gcn.deepgcn import DeepGCN
from training.gcn.onnx_export import Affordance, export, export_neighbours
from training.gcn.regraph import REGRAPH_TOLERANCE, network_of, regraph, weights_from_onnx


def session(path):
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def run(path: Path, x: np.ndarray) -> np.ndarray:
    """An exported file's output for features x (one cloud, or its rotated copies), fed the
    neighbour lists the ranking beside it gives for the first copy's xyz where it takes them."""
    network = session(path)
    feed = {"features": x}
    shapes = {i.name: i.shape for i in network.get_inputs()}
    if NEIGHBOURS_INPUT in shapes:
        ranking = NeighbourGraph(
            path.parent / NEIGHBOURS_FILE, ort.SessionOptions(), ["CPUExecutionProvider"]
        )
        feed[NEIGHBOURS_INPUT] = ranking.lists(x[0, :, :3], shapes[NEIGHBOURS_INPUT][-1])
    return network.run(None, feed)[0]


@pytest.mark.filterwarnings("ignore::torch.jit.TracerWarning")  # k of top-k is fixed at export
@pytest.mark.parametrize(("effector", "channels", "batch"), [("suction", 9, 1), ("gripper", 6, 16)])
def test_fast_variant_runs_the_same_in_onnxruntime(tmp_path, effector, channels, batch):
    torch.manual_seed(0)
    model = DeepGCN(channels, 3, "fast", k=8, channels=16).eval()
    path = export(model, effector, tmp_path / f"{effector}.onnx", points=400)
    graph = onnx.load(str(path))
    assert graph.opset_import[0].version >= 17
    assert [i.name for i in graph.graph.input] == ["features", NEIGHBOURS_INPUT]
    assert [o.name for o in graph.graph.output] == ["affordance"]
    assert (tmp_path / NEIGHBOURS_FILE).exists()  # what ranks the lists, beside it
    wrapper = Affordance(model)
    for n in (300, 700):  # a point count the export did not see
        x = torch.rand(batch, n, channels)
        if effector == "gripper":  # rotated copies of one cloud, as the service sends them
            angles = torch.arange(batch) * (2 * np.pi / batch)
            c, s = torch.cos(angles)[:, None], torch.sin(angles)[:, None]
            xyz = x[:1, :, :3].expand(batch, -1, -1)
            turned = torch.stack(
                [
                    c * xyz[..., 0] + s * xyz[..., 1],
                    -s * xyz[..., 0] + c * xyz[..., 1],
                    xyz[..., 2],
                ],
                dim=-1,
            )
            x = torch.cat([turned, x[:1, :, 3:].expand(batch, -1, -1)], dim=-1)
        with torch.no_grad():
            expected = wrapper(x).numpy()
        got = run(path, x.numpy())
        assert got.shape == (batch, n)
        np.testing.assert_allclose(got, expected, atol=1e-4)
        top = max(1, n // 100)
        for row in range(batch):
            best_torch = set(np.argsort(-expected[row])[:top])
            best_onnx = set(np.argsort(-got[row])[:top])
            assert len(best_torch & best_onnx) >= 0.8 * top


def _topk_columns(distances: np.ndarray, count: int) -> np.ndarray:
    """onnxruntime's TopK (smallest, sorted) of each row: the order the lists had when the
    ranking graph ended in it."""
    from onnx import TensorProto, helper

    graph = helper.make_graph(
        [helper.make_node("TopK", ["d", "k"], ["v", "i"], axis=-1, largest=0, sorted=1)],
        "topk",
        [
            helper.make_tensor_value_info("d", TensorProto.FLOAT, [None, None]),
            helper.make_tensor_value_info("k", TensorProto.INT64, [1]),
        ],
        [
            helper.make_tensor_value_info("v", TensorProto.FLOAT, None),
            helper.make_tensor_value_info("i", TensorProto.INT64, None),
        ],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    topk = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    return topk.run(None, {"d": distances, "k": np.array([count])})[1]


@pytest.mark.filterwarnings("ignore::torch.jit.TracerWarning")
def test_the_ranking_is_topk_s_order_ties_across_the_cut_included(tmp_path):
    """The service's sort of the graph's distances gives the lists TopK gave, on clouds with
    many equal distances (a coarse grid, duplicated points: ties inside the lists and across
    their cut), and the first k of a longer ranking are the lists ranked for k alone (two
    networks of one cloud read the larger one's)."""
    ranking = session(export_neighbours(tmp_path))
    rng = np.random.default_rng(4)
    for n in (300, 700):
        xyz = (np.round(rng.random((1, n, 3)) * 8) / 8).astype(np.float32)  # a coarse grid
        xyz[0, n // 2 :] = xyz[0, : n - n // 2]  # every point twice
        distances = ranking.run(None, {"xyz": xyz})[0][0]
        longest = nearest_sorted(distances, 252)
        for k in (1, 40, 96, 208, 252):
            alone = nearest_sorted(distances, k)
            np.testing.assert_array_equal(alone, _topk_columns(distances, k))
            np.testing.assert_array_equal(longest[:, :k], alone)


def test_a_negative_zero_distance_ranks_as_zero():
    distances = np.array([[0.5, -0.0, 0.0, 0.25]], dtype=np.float32)
    np.testing.assert_array_equal(nearest_sorted(distances, 3), [[1, 2, 3]])


def test_a_ranking_graph_from_an_earlier_exporter_is_refused_with_the_way_out(tmp_path):
    """A graph that ends in TopK (what earlier exports wrote beside their networks) is not
    ranked as if it gave distances: the error names the file and the command that rewrites it."""

    class Ranked(torch.nn.Module):
        def forward(self, xyz):
            return torch.cdist(xyz, xyz).topk(4, dim=-1, largest=False).indices

    path = tmp_path / NEIGHBOURS_FILE
    torch.onnx.export(
        Ranked(), (torch.rand(1, 50, 3),), str(path), input_names=["xyz"],
        output_names=[NEIGHBOURS_INPUT], opset_version=18, dynamo=False,
    )  # fmt: skip
    with pytest.raises(GraspdError, match="graspd-export --regraph"):
        NeighbourGraph(path, ort.SessionOptions(), ["CPUExecutionProvider"])


@pytest.mark.filterwarnings("ignore::torch.jit.TracerWarning")
def test_multi_angle_gripper_exports_one_cloud_to_sixteen_rows(tmp_path):
    torch.manual_seed(1)
    model = DeepGCN(6, 3, "fast", k=8, channels=16, angles=16).eval()
    path = export(model, "gripper", tmp_path / "gripper.onnx", points=400)
    x = torch.rand(1, 500, 6)
    with torch.no_grad():
        expected = torch.softmax(model(x), dim=-1)[0, :, :, 0].T.numpy()
    got = run(path, x.numpy())
    assert not model.training  # exporting leaves the network as it was
    assert got.shape == (16, 500)
    np.testing.assert_allclose(got, expected, atol=1e-4)


@pytest.fixture(scope="module")
def real_cloud(realdata):
    """2048 sampled points of a real SR300 scene, preprocessed by the service."""
    from service.core.scene import load_scene
    from service.perception.pipeline import preprocess, sample_indices

    result = preprocess(load_scene(realdata / "arc-suction"))
    idx, _ = sample_indices(len(result.points_bin), 2048, 0)
    return result.points_bin[idx], result.colors[idx], result.normals_bin[idx]


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::torch.jit.TracerWarning")
@pytest.mark.parametrize("variant", ["fast", "paper"])
@pytest.mark.parametrize("effector", ["suction", "gripper"])
def test_onnx_ranks_a_real_scene_as_torch_does(tmp_path, real_cloud, variant, effector):
    """The paper-sized networks: the best 1 % of a real scene's points are the same points in
    onnxruntime and torch. The paper variant may flip near-tied feature-space neighbours,
    which spread through its dynamic layers: measured 0.55 of them shared for the 14-layer
    suction net, 0.9-1.0 per rotation for the 7-layer gripper (fast: 1.0); chance is 0.01."""
    from service.grasping.inference import AffordanceModel, default_features, network_input
    from training.gcn.deepgcn import gripper_model, suction_model

    torch.manual_seed(0)
    model = (suction_model if effector == "suction" else gripper_model)(variant).eval()
    path = export(model, effector, tmp_path / "m.onnx")
    got = AffordanceModel(path, effector, "per-rotation").scores(*real_cloud)
    features = default_features(effector)
    x = torch.from_numpy(network_input(effector, "per-rotation", features, *real_cloud))
    with torch.no_grad():
        expected = Affordance(model)(x).numpy()
    expected = expected[0] if effector == "suction" else expected
    rows = [(got, expected)] if effector == "suction" else list(zip(got, expected, strict=True))
    top = len(real_cloud[0]) // 100
    overlaps = [len(set(np.argsort(-g)[:top]) & set(np.argsort(-e)[:top])) / top for g, e in rows]
    assert min(overlaps) >= (0.95 if variant == "fast" else 0.3), overlaps


@pytest.mark.filterwarnings("ignore::torch.jit.TracerWarning")
def test_half_stored_weights_halve_the_file_and_keep_the_ranking(tmp_path):
    from training.gcn.onnx_export import store_half

    torch.manual_seed(2)
    model = DeepGCN(9, 3, "fast", k=8, channels=32).eval()
    full = export(model, "suction", tmp_path / "full.onnx", points=400)
    half = store_half(export(model, "suction", tmp_path / "half.onnx", points=400))
    assert half.stat().st_size < 0.6 * full.stat().st_size
    x = np.random.default_rng(0).random((1, 1000, 9), dtype=np.float32)
    a, b = run(full, x)[0], run(half, x)[0]
    np.testing.assert_allclose(b, a, atol=5e-3)
    top = set(np.argsort(-a)[:20]) & set(np.argsort(-b)[:20])
    assert len(top) >= 18


def _shipped_copy(tmp_path: Path, name: str) -> Path:
    """A shipped card and its ONNX files, copied where a test may rewrite them."""
    models = Path(__file__).resolve().parent.parent / "models"
    for file in (f"{name}.json", f"{name}.onnx", NEIGHBOURS_FILE):
        shutil.copy(models / file, tmp_path / file)
    return tmp_path / f"{name}.json"


@pytest.mark.filterwarnings("ignore::torch.jit.TracerWarning")
def test_regraph_rewrites_a_shipped_file_to_the_same_probabilities(tmp_path):
    """The shipped gripper network's weights read back from its own file and exported again:
    every weight found (folded BatchNorm and transposed matrices included), the same
    probabilities, and a card that pins the new file and keeps its figures."""
    card_path = _shipped_copy(tmp_path, "gripper")
    before = load_card(card_path)
    card, worst = regraph(card_path)
    assert worst <= REGRAPH_TOLERANCE
    assert load_card(card_path) == card  # the pins match the files written
    assert card.graph is not None and card.graph.file == NEIGHBOURS_FILE
    assert card.evaluation == before.evaluation and card.training == before.training
    model = network_of(card)
    weights = weights_from_onnx(tmp_path / card.onnx.file, model)
    assert set(weights) == {k for k in model.state_dict() if "num_batches_tracked" not in k}


@pytest.mark.filterwarnings("ignore::torch.jit.TracerWarning")
def test_regraph_refuses_a_rewrite_that_changes_the_function(tmp_path, monkeypatch):
    """A rewrite whose probabilities differ (here: one weight nudged before export) is refused
    and both files stay as they were."""
    card_path = _shipped_copy(tmp_path, "gripper")
    files = {p: p.read_bytes() for p in tmp_path.iterdir()}
    real_export = regraph_module.export

    def nudged(model, *args, **kwargs):
        with torch.no_grad():
            model.prediction[-1].bias[0] += 0.5
        return real_export(model, *args, **kwargs)

    monkeypatch.setattr(regraph_module, "export", nudged)
    with pytest.raises(GraspdError, match="not the same function"):
        regraph(card_path)
    assert {p: p.read_bytes() for p in tmp_path.iterdir()} == files
