"""DeepGCN affordance networks (paper Sec. 3.3 and Figs. 9-10, after Li et al.'s DeepGCN).

Input (B, N, C) point features, output (B, N, 3) logits of good, bad, neutral; the affordance
is the softmax probability of "good". Two variants, the same layers and weights, different
graphs:

- "paper": the head's k-NN graph on xyz, then residual blocks that rebuild a dilated k-NN
  graph in feature space at every layer (dilation 1, 1, 2, ..., L-1; stochastic dilation while
  training). The N x N feature distances dominate its cost.
- "fast": one dilated k-NN list from xyz, computed once per cloud and shared by every layer
  (rotation about z leaves it unchanged, so the 16 gripper rotations share it too), and each
  EdgeConv evaluated from per-point linear terms and a max over gathered neighbours — the same
  function as the edge-wise layer on that graph, without a convolution per edge.

Gripper heads: "per-rotation" (the paper: one pass per each of the 16 rotated clouds, 3
logits per point) or "multi-angle" (one pass over the unrotated cloud, 16 x 3 logits per
point, one set per gripper angle): 16 times less computation for the same backbone.
"""

from __future__ import annotations

import torch
from torch import nn

from service.grasping.gripper_angles import GRIPPER_ANGLES
from training.gcn.train_config import GripperHead, Variant


def sorted_neighbours(x: torch.Tensor, count: int) -> torch.Tensor:
    """(B, N, count) indices of each point's `count` nearest points (itself first) in the
    feature space of x (B, N, C)."""
    distances = torch.cdist(x, x)
    return distances.topk(min(count, x.shape[1]), dim=-1, largest=False).indices


def dilate(
    neighbours: torch.Tensor, k: int, d: int, stochastic: bool, epsilon: float
) -> torch.Tensor:
    """(B, N, k) of a sorted (B, N, >= k*d) list: every d-th; with probability epsilon (when
    `stochastic`) k picked at random among the k*d nearest instead (DeepGCN's stochastic
    dilation)."""
    pool = neighbours[:, :, : k * d]
    if d > 1 and stochastic and torch.rand(()) < epsilon:
        pick = torch.randperm(pool.shape[-1], device=pool.device)[:k].sort().values
        return pool[:, :, pick]
    return pool[:, :, ::d][:, :, :k]


def gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """(B, N, k, C) features x (B, N, C) of the neighbours idx (B, N, k)."""
    B, N, k = idx.shape
    flat = idx.reshape(B, N * k, 1).expand(-1, -1, x.shape[-1])
    return torch.gather(x, 1, flat).reshape(B, N, k, x.shape[-1])


class EdgeConv(nn.Module):
    """h_i = max_j ReLU(BN(W [x_i, x_j - x_i] + b)) over the graph neighbours j of i.

    `fast` evaluates it without a convolution per edge: W [x_i, x_j - x_i] = A_i + B_j with
    A = (W1 - W2) x + b and B = W2 x; BatchNorm is a per-channel affine map (with training
    statistics of the edge values, which follow from A and the gathered B), so the max over
    j moves inside onto B_j — a min where the affine scale is negative — and the ReLU after.
    B is projected with each channel's sign, so that every extreme is a max (negation is exact:
    the same numbers), and its rows are gathered by one flat index (no index tensor as wide as
    the channels: in onnxruntime, expanding that index and gathering by it took 30 % of the
    suction network's time).
    """

    def __init__(self, in_channels: int, out_channels: int, fast: bool) -> None:
        super().__init__()
        self.linear = nn.Linear(2 * in_channels, out_channels)
        self.norm = nn.BatchNorm1d(out_channels)
        self.fast = fast

    def forward(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        return self._fast(x, idx) if self.fast else self._edges(x, idx)

    def _edges(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        neighbours = gather(x, idx)
        centre = x.unsqueeze(2).expand_as(neighbours)
        edges = self.linear(torch.cat([centre, neighbours - centre], dim=-1))
        B, N, k, C = edges.shape
        edges = self.norm(edges.reshape(-1, C)).reshape(B, N, k, C)
        return torch.relu(edges).max(dim=2).values

    def _fast(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        c = x.shape[-1]
        w1, w2 = self.linear.weight[:, :c], self.linear.weight[:, c:]
        a = x @ (w1 - w2).T + self.linear.bias  # (B, N, C)
        norm = self.norm
        if norm.training:
            return self._fast_training(x, idx, a, w2)
        scale = norm.weight / torch.sqrt(norm.running_var + norm.eps)
        shift = norm.bias - scale * norm.running_mean
        sign = torch.where(scale >= 0, 1.0, -1.0).to(a.dtype)
        signed = x @ (w2 * sign[:, None]).T  # (B, N, C): sign * B, so every extreme is a max
        B, N = idx.shape[:2]
        neighbours = signed.reshape(B * N, -1)[batch_rows(idx)]  # (B * N, k, C), one gather
        extreme = sign * neighbours.max(dim=1).values.reshape(B, N, -1)
        return torch.relu(scale * (a + extreme) + shift)

    def _fast_training(
        self, x: torch.Tensor, idx: torch.Tensor, a: torch.Tensor, w2: torch.Tensor
    ) -> torch.Tensor:
        """The fast form with BatchNorm's batch statistics, without a (B, N, k, C) tensor:
        the sign of each channel's BatchNorm scale is its weight's, so B is projected with
        that sign and every extreme is a max; the neighbours' max and mean come from
        `neighbour_max_mean`, and the mean of B_j squared over the edges is a sum over points
        weighted by how often each is a neighbour."""
        norm = self.norm
        sign = torch.where(norm.weight >= 0, 1.0, -1.0).to(a.dtype).detach()
        signed = x @ (w2 * sign[:, None]).T  # (B, N, C): sign * B
        rows = batch_rows(idx)
        top, mean_signed = neighbour_max_mean(signed, rows)
        mean_b = sign * mean_signed  # (B, N, C): the mean of B_j over i's neighbours
        B, N, k = idx.shape
        # how often each point is some point's neighbour j
        uses = torch.bincount(rows.reshape(-1), minlength=B * N).to(a.dtype)
        count = B * N * k
        square_b = (uses[:, None] * signed.reshape(B * N, -1) ** 2).sum(dim=0) / count
        mean = a.mean(dim=(0, 1)) + mean_b.mean(dim=(0, 1))
        square = (a**2).mean(dim=(0, 1)) + 2 * (a * mean_b).mean(dim=(0, 1)) + square_b
        var = square - mean**2
        with torch.no_grad():
            m = norm.momentum
            norm.running_mean.mul_(1 - m).add_(m * mean)
            norm.running_var.mul_(1 - m).add_(m * var * count / max(count - 1, 1))
            norm.num_batches_tracked += 1
        scale = norm.weight / torch.sqrt(var + norm.eps)
        shift = norm.bias - scale * mean
        return torch.relu(scale * (a + sign * top) + shift)


def batch_rows(idx: torch.Tensor) -> torch.Tensor:
    """(B * N, k) rows of the neighbours idx (B, N, k) among the batch's B * N points."""
    B, N, k = idx.shape
    return (idx + N * torch.arange(B).view(B, 1, 1)).reshape(B * N, k)


def neighbour_max_mean(
    values: torch.Tensor, rows: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, N, C) max and mean of `values` (B, N, C) over each point's neighbours, rows (B * N, k),
    one neighbour at a time, so that neither pass holds a (B, N, k, C) tensor; the max's
    gradient goes to the first neighbour that gave it (as torch.max picks one), the mean's to
    all of them."""
    return _NeighbourMaxMean.apply(values, rows)


class _NeighbourMaxMean(torch.autograd.Function):
    @staticmethod
    def forward(ctx, values: torch.Tensor, rows: torch.Tensor):
        """The max, and for each (point, channel) the slot of the neighbour that first gave it
        (a byte: a later neighbour takes the slot only where it is strictly greater, and slots
        only grow, so the running maximum of `slot * greater` is the last such slot)."""
        B, N, C = values.shape
        k = rows.shape[1]
        assert k <= 256, "neighbour slots are kept in one byte"
        flat = values.reshape(B * N, C)
        columns = rows.T.contiguous()  # (k, B * N): one neighbour's rows, contiguous
        top = flat.index_select(0, columns[0])
        total = top.clone()
        neighbour = torch.empty_like(top)
        greater = torch.empty(top.shape, dtype=torch.bool)
        slot = torch.zeros(top.shape, dtype=torch.uint8)
        code = torch.empty_like(slot)
        for t in range(1, k):
            torch.index_select(flat, 0, columns[t], out=neighbour)
            total += neighbour
            torch.gt(neighbour, top, out=greater)
            torch.mul(greater.view(torch.uint8), t, out=code)
            torch.maximum(slot, code, out=slot)
            torch.maximum(top, neighbour, out=top)
        ctx.save_for_backward(columns, slot)
        return top.reshape(B, N, C), (total / k).reshape(B, N, C)

    @staticmethod
    def backward(ctx, grad_top: torch.Tensor, grad_mean: torch.Tensor):
        """The max's gradient scattered once to the neighbours its slots name; the mean's share
        added one neighbour at a time."""
        columns, slot = ctx.saved_tensors
        n, c = slot.shape
        source = columns.T.gather(1, slot.long())  # (B * N, C): the row that gave each max
        grad = torch.zeros(n * c, dtype=grad_top.dtype)
        channel = torch.arange(c)
        grad.index_add_(0, (source * c + channel).reshape(-1), grad_top.reshape(-1))
        grad = grad.view(n, c)
        share = grad_mean.reshape(n, c) / len(columns)
        for column in columns:
            grad.index_add_(0, column, share)
        return grad.reshape(grad_mean.shape), None


class DeepGCN(nn.Module):
    """Head EdgeConv on xyz, L - 1 residual EdgeConv blocks with growing dilation, fusion to
    1024 with a global max, and a per-point prediction 512 -> 256 -> dropout -> classes (per
    angle when `angles` > 1).

    The first prediction layer sees [global feature, local features]; the global feature is
    the same for every point of a cloud, so its share of that layer is computed once per
    cloud (the same function, about a third less arithmetic per point)."""

    def __init__(
        self,
        in_channels: int,
        layers: int,
        variant: Variant = "paper",
        k: int = 16,
        channels: int = 64,
        classes: int = 3,
        epsilon: float = 0.2,
        dropout: float = 0.3,
        angles: int = 1,
    ) -> None:
        super().__init__()
        fast = variant == "fast"
        self.variant, self.k, self.layers, self.epsilon = variant, k, layers, epsilon
        self.angles, self.classes = angles, classes
        self.head = EdgeConv(in_channels, channels, fast)
        self.blocks = nn.ModuleList(EdgeConv(channels, channels, fast) for _ in range(layers - 1))
        self.fusion = nn.Sequential(nn.Linear(channels * layers, 1024), _PointNorm(1024), nn.ReLU())
        self.prediction = nn.Sequential(
            nn.Linear(1024 + channels * layers, 512),
            _PointNorm(512),
            nn.ReLU(),
            nn.Linear(512, 256),
            _PointNorm(256),
            nn.ReLU(),
            nn.Dropout(dropout),
            nn.Linear(256, classes * angles),
        )

    @property
    def graph_size(self) -> int:
        """Neighbours in the fast variant's shared list: k times the largest dilation."""
        return self.k * max(self.layers - 1, 1)

    def graph(self, xyz: torch.Tensor) -> torch.Tensor:
        """The fast variant's shared neighbour list (B, N, graph_size) from xyz."""
        return sorted_neighbours(xyz, self.graph_size)

    def forward(self, features: torch.Tensor, graph: torch.Tensor | None = None) -> torch.Tensor:
        """(B, N, C) -> (B, N, classes) logits, or (B, N, angles, classes) when angles > 1.
        `graph`: a precomputed `graph(xyz)` (fast variant), e.g. shared by rotated copies of
        one cloud."""
        xyz = features[..., :3]
        stochastic = self.training
        if self.variant == "fast":
            graph = self.graph(xyz) if graph is None else graph
            h = self.head(features, dilate(graph, self.k, 1, False, 0.0))
        else:
            h = self.head(features, sorted_neighbours(xyz, self.k))
        outputs = [h]
        for d, block in enumerate(self.blocks, start=1):
            if self.variant == "fast":
                idx = dilate(graph, self.k, d, stochastic, self.epsilon)
            else:
                idx = dilate(sorted_neighbours(h, self.k * d), self.k, d, stochastic, self.epsilon)
            h = block(h, idx) + h
            outputs.append(h)
        local = torch.cat(outputs, dim=-1)
        fused = self.global_feature(local)  # (B, 1, 1024)
        first = self.prediction[0]
        width = fused.shape[-1]
        per_cloud = fused @ first.weight[:, :width].T + first.bias  # (B, 1, 512)
        logits = self.prediction[1:](local @ first.weight[:, width:].T + per_cloud)
        if self.angles == 1:
            return logits
        return logits.reshape(*logits.shape[:2], self.angles, self.classes)

    def global_feature(self, local: torch.Tensor) -> torch.Tensor:
        """(B, 1, 1024): `fusion` on each point's local features (B, N, C), maxed over the
        points. Evaluated (and so exported) with the channels first, (B, 1024, N), so that the
        max runs along contiguous memory: onnxruntime's ReduceMax over the points of (B, N,
        1024) took 17 ms of the suction network's 90 on one thread, along the last axis under
        1 ms. Training keeps the points-first form, which torch runs faster (a gripper step
        of 6 clouds 757 against 871 ms)."""
        if self.training:
            return self.fusion(local).max(dim=1, keepdim=True).values
        linear, norm = self.fusion[0], self.fusion[1].norm
        per_point = linear.weight @ local.transpose(1, 2) + linear.bias[:, None]
        return torch.relu(norm(per_point)).amax(dim=2).unsqueeze(1)


class _PointNorm(nn.Module):
    """BatchNorm over the channels of (B, N, C) point features."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.norm = nn.BatchNorm1d(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x.reshape(-1, x.shape[-1])).reshape(x.shape)


def suction_model(variant: Variant = "paper") -> DeepGCN:
    """The paper's suction network: 14 layers on 9-D features (xyz, rgb, normal)."""
    return DeepGCN(9, 14, variant)


def gripper_model(variant: Variant = "paper", head: GripperHead = "per-rotation") -> DeepGCN:
    """The paper's gripper network: 7 layers on 6-D features (xyz, rgb), one pass per rotation;
    or the same backbone with a head predicting all 16 angles from one pass."""
    return DeepGCN(6, 7, variant, angles=1 if head == "per-rotation" else GRIPPER_ANGLES)
