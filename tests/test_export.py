"""ONNX export: onnxruntime gives what torch gives, at any point count."""

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from training.export import Affordance, export
from training.models import DeepGCN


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
