"""The DeepGCN networks: the fast EdgeConv computes the edge-wise layer exactly, the shared
xyz graph ignores rotation about z, and both variants train."""

import math

import pytest
import torch

from training.gcn.deepgcn import (
    DeepGCN,
    EdgeConv,
    dilate,
    gripper_model,
    sorted_neighbours,
    suction_model,
)


def edge_pair(cin=5, cout=7, seed=0):
    torch.manual_seed(seed)
    slow = EdgeConv(cin, cout, fast=False).double()
    with torch.no_grad():
        slow.norm.weight.uniform_(-1.5, 1.5)  # negative scales too: the max becomes a min
        slow.norm.bias.uniform_(-0.5, 0.5)
    fast = EdgeConv(cin, cout, fast=True).double()
    fast.load_state_dict(slow.state_dict())
    return slow, fast


@pytest.mark.parametrize("training", [True, False])
def test_fast_edgeconv_is_the_edgewise_layer(training):
    slow, fast = edge_pair()
    x = torch.randn(2, 50, 5, dtype=torch.float64)
    idx = dilate(sorted_neighbours(x[..., :3], 12), 4, 3, False, 0.0)
    if not training:
        with torch.no_grad():
            slow.norm.running_mean.uniform_(-0.3, 0.3)
            slow.norm.running_var.uniform_(0.5, 2.0)
        fast.load_state_dict(slow.state_dict())
        slow.eval(), fast.eval()
    torch.testing.assert_close(fast(x, idx), slow(x, idx), rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(fast.norm.running_mean, slow.norm.running_mean)
    torch.testing.assert_close(fast.norm.running_var, slow.norm.running_var)


@pytest.mark.parametrize("duplicated", [False, True])
def test_fast_edgeconv_trains_as_the_edgewise_layer(duplicated):
    """The training form's gradients (no (B, N, k, C) tensor, one max per channel) are the
    edge-wise layer's, for the input and every parameter; with every point there twice (as a
    cloud sampled with replacement has some), maxima tie: which copy gets the gradient is the
    max kernel's choice (torch's is not always the first on every CPU), so a point's gradient
    is compared summed over its two copies."""
    slow, fast = edge_pair()
    x = torch.randn(2, 50, 5, dtype=torch.float64)
    if duplicated:
        x[:, 25:] = x[:, :25]
    idx = dilate(sorted_neighbours(x[..., :3], 12), 4, 1 if duplicated else 3, False, 0.0)
    weights = torch.randn(2, 50, 7, dtype=torch.float64)
    grads = []
    for layer in (slow, fast):
        inputs = x.clone().requires_grad_()
        (layer(inputs, idx) * weights).sum().backward()
        point_grad = inputs.grad[:, :25] + inputs.grad[:, 25:] if duplicated else inputs.grad
        grads.append([point_grad] + [p.grad for p in layer.parameters()])
    for g_slow, g_fast in zip(*grads, strict=True):
        torch.testing.assert_close(g_fast, g_slow, rtol=1e-9, atol=1e-9)


def test_the_training_graph_is_the_networks_graph():
    """train_step's k-d tree lists are DeepGCN.graph's (float64: no rounding ties)."""
    from training.gcn.train_gcn import xyz_graph

    model = suction_model("fast")
    xyz = torch.rand(2, 300, 3, dtype=torch.float64)
    assert torch.equal(xyz_graph(xyz, model.graph_size), model.graph(xyz))


def test_dilation_takes_every_dth_and_stochastic_only_when_asked():
    neighbours = torch.arange(40).reshape(1, 1, 40)
    assert dilate(neighbours, 4, 3, False, 1.0).tolist() == [[[0, 3, 6, 9]]]
    torch.manual_seed(0)
    random = dilate(neighbours, 4, 3, True, 1.0)
    assert random.shape == (1, 1, 4) and (random < 12).all() and random.unique().numel() == 4


def test_the_shared_xyz_graph_ignores_rotation_about_z():
    torch.manual_seed(1)
    xyz = torch.rand(1, 300, 3)
    c, s = math.cos(0.7), math.sin(0.7)
    R = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    model = DeepGCN(3, 3, "fast")
    torch.testing.assert_close(model.graph(xyz @ R.T), model.graph(xyz), rtol=0, atol=0)


@pytest.mark.parametrize("variant", ["paper", "fast"])
def test_paper_sized_networks_give_three_logits_per_point(variant):
    torch.manual_seed(2)
    suction, gripper = suction_model(variant).eval(), gripper_model(variant).eval()
    assert len(suction.blocks) == 13 and len(gripper.blocks) == 6
    with torch.no_grad():
        assert suction(torch.rand(1, 512, 9)).shape == (1, 512, 3)
        out = gripper(torch.rand(2, 512, 6))
    assert out.shape == (2, 512, 3) and torch.isfinite(out).all()


@pytest.mark.parametrize("variant", ["paper", "fast"])
def test_a_small_network_learns_a_separable_labelling(variant):
    """Points above z = 0.5 are good, below bad: a few Adam steps bring the loss well down."""
    torch.manual_seed(3)
    model = DeepGCN(3, 3, variant, k=8, channels=16)
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-2)
    losses = []
    for _ in range(40):
        points = torch.rand(2, 256, 3)
        labels = (points[..., 2] < 0.5).long()  # 0 good, 1 bad
        loss = torch.nn.functional.cross_entropy(model(points).reshape(-1, 3), labels.reshape(-1))
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(loss.item())
    assert sum(losses[-5:]) / 5 < 0.5 * sum(losses[:5]) / 5


def test_the_global_feature_share_is_the_concatenated_layer():
    """Computing the global feature's share of the first prediction layer once per cloud gives
    the layer on [global, local] as the paper writes it."""
    torch.manual_seed(4)
    model = DeepGCN(6, 3, "fast", k=8, channels=16).eval()
    x = torch.rand(2, 200, 6)
    captured = {}
    feature = model.global_feature

    def capture(local: torch.Tensor) -> torch.Tensor:
        captured["local"] = local
        return feature(local)

    model.global_feature = capture
    with torch.no_grad():
        got = model(x)
        local = captured["local"]
        fused = model.fusion(local).max(dim=1, keepdim=True).values.expand(-1, local.shape[1], -1)
        expected = model.prediction(torch.cat([fused, local], dim=-1))
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)


def test_the_global_feature_evaluated_channels_first_is_the_fusion_maxed_over_points():
    """The channels-first global feature a trained network is exported with is `fusion` then
    the max over points, the form training uses."""
    torch.manual_seed(6)
    model = DeepGCN(6, 3, "fast", k=8, channels=16)
    local = torch.rand(2, 300, 48)
    with torch.no_grad():
        model.train()
        model(torch.rand(2, 300, 6))  # running statistics away from their initial values
        model.eval()
        expected = model.fusion(local).max(dim=1, keepdim=True).values
        got = model.global_feature(local)
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)


def test_the_multi_angle_head_gives_three_logits_per_angle():
    torch.manual_seed(5)
    model = gripper_model("fast", "multi-angle").eval()
    with torch.no_grad():
        out = model(torch.rand(1, 300, 6))
    assert out.shape == (1, 300, 16, 3) and torch.isfinite(out).all()
    assert len(model.blocks) == 6
