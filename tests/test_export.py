"""ONNX export: onnxruntime gives what torch gives, at any point count; a shipped file
rewritten by today's exporter gives what it gave."""

import shutil
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
from onnx import numpy_helper

import training.gcn.regraph as regraph_module
from service.core.errors import GraspdError
from service.grasping.model_card import load_card
from training.gcn.deepgcn import DeepGCN
from training.gcn.onnx_export import Affordance, export, graph_request
from training.gcn.regraph import REGRAPH_TOLERANCE, network_of, regraph, weights_from_onnx


def session(path):
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


@pytest.mark.filterwarnings("ignore::torch.jit.TracerWarning")  # k of top-k is fixed at export
@pytest.mark.parametrize(("effector", "channels", "batch"), [("suction", 9, 1), ("gripper", 6, 16)])
def test_fast_variant_runs_the_same_in_onnxruntime(tmp_path, effector, channels, batch):
    torch.manual_seed(0)
    model = DeepGCN(channels, 3, "fast", k=8, channels=16).eval()
    path = export(model, effector, tmp_path / f"{effector}.onnx", points=400)
    graph = onnx.load(str(path))
    assert graph.opset_import[0].version >= 17
    assert [i.name for i in graph.graph.input] == ["features"]
    assert [o.name for o in graph.graph.output] == ["affordance"]
    wrapper = Affordance(model, share_graph=effector == "gripper")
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
        got = session(path).run(None, {"features": x.numpy()})[0]
        assert got.shape == (batch, n)
        np.testing.assert_allclose(got, expected, atol=1e-4)
        top = max(1, n // 100)
        for row in range(batch):
            best_torch = set(np.argsort(-expected[row])[:top])
            best_onnx = set(np.argsort(-got[row])[:top])
            assert len(best_torch & best_onnx) >= 0.8 * top


def test_the_graph_asks_topk_for_a_selection_count_only_where_the_heap_is_slower():
    assert graph_request(208, 2048) == 252  # suction at 2048 points: onnxruntime selects
    assert graph_request(96, 2048) == 96  # gripper: the heap of 96 is cheaper
    assert graph_request(300, 2048) == 300  # already past the heap
    assert graph_request(208, 8192) == 208  # selection would be 688
    assert graph_request(40, 400) == graph_request(64, 400) == 78  # from half the count up
    assert graph_request(38, 400) == 38


@pytest.mark.filterwarnings("ignore::torch.jit.TracerWarning")
def test_a_graph_asking_for_more_neighbours_keeps_the_network_s_own_list(tmp_path, monkeypatch):
    """40 neighbours of 400 points ask TopK for 78 and keep the first 40: onnxruntime gives the
    probabilities, to the bit, of the graph that asks for exactly 40, on clouds with many equal
    distances (both break ties towards the lower index), and torch's where there are none."""
    import training.gcn.onnx_export as onnx_export

    torch.manual_seed(3)
    model = DeepGCN(9, 6, "fast", k=8, channels=16).eval()
    assert model.graph_size == 40
    path = export(model, "suction", tmp_path / "suction.onnx", points=400)
    with monkeypatch.context() as patch:
        patch.setattr(onnx_export, "graph_request", lambda size, points: size)
        exact = export(model, "suction", tmp_path / "exact.onnx", points=400)
    assert _topk_counts(path) == [78] and _topk_counts(exact) == [40]
    rng = np.random.default_rng(4)
    for n in (300, 700):
        x = rng.random((1, n, 9), dtype=np.float32)
        with torch.no_grad():
            expected = torch.softmax(model(torch.from_numpy(x)), dim=-1)[..., 0].numpy()
        np.testing.assert_allclose(session(path).run(None, {"features": x})[0], expected, atol=1e-4)
        x[0, :, :3] = np.round(x[0, :, :3] * 8) / 8  # a coarse grid: many equal distances
        got, want = (session(f).run(None, {"features": x})[0] for f in (path, exact))
        assert np.array_equal(got, want)


def _topk_counts(path: Path) -> list[int]:
    """The k each TopK node of an ONNX file asks for (a Constant node's value)."""
    nodes = onnx.load(str(path)).graph.node
    constants = {n.output[0]: n for n in nodes if n.op_type == "Constant"}
    return [
        int(numpy_helper.to_array(constants[n.input[1]].attribute[0].t)[0])
        for n in nodes
        if n.op_type == "TopK"
    ]


@pytest.mark.filterwarnings("ignore::torch.jit.TracerWarning")
def test_multi_angle_gripper_exports_one_cloud_to_sixteen_rows(tmp_path):
    torch.manual_seed(1)
    model = DeepGCN(6, 3, "fast", k=8, channels=16, angles=16).eval()
    path = export(model, "gripper", tmp_path / "gripper.onnx", points=400)
    x = torch.rand(1, 500, 6)
    with torch.no_grad():
        expected = torch.softmax(model(x), dim=-1)[0, :, :, 0].T.numpy()
    got = session(path).run(None, {"features": x.numpy()})[0]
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
        expected = Affordance(model, share_graph=effector == "gripper")(x).numpy()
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
    a = session(full).run(None, {"features": x})[0][0]
    b = session(half).run(None, {"features": x})[0][0]
    np.testing.assert_allclose(b, a, atol=5e-3)
    top = set(np.argsort(-a)[:20]) & set(np.argsort(-b)[:20])
    assert len(top) >= 18


def _shipped_copy(tmp_path: Path, name: str) -> Path:
    """A shipped card and its ONNX file, copied where a test may rewrite them."""
    models = Path(__file__).resolve().parent.parent / "models"
    for suffix in (".json", ".onnx"):
        shutil.copy(models / f"{name}{suffix}", tmp_path / f"{name}{suffix}")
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
    assert load_card(card_path) == card  # the pin matches the file written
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
