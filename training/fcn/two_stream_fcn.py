"""The 2D baseline of the paper (its Sec. 2 and 4.3, after Zeng et al. 2018): a two-stream fully
convolutional ResNet. One trunk reads the colour image, one the depth (replicated to 3
channels); their features are concatenated, 1x1 convolutions give 3 classes (neutral, good,
bad, in training.data.annotation_tools' order) per pixel, and bilinear upsampling returns to
the input size.

The trunks are written here in plain torch (torchvision would need another torch build on
these machines, see docs/gcn-vs-fcn.md) and initialized from scratch (He init): no pretrained
weights can be downloaded here. `depth` 101 is the paper's ResNet-101; 18 is the smaller trunk
CPU time forces.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

BLOCKS = {
    18: ("basic", (2, 2, 2, 2)),
    50: ("bottleneck", (3, 4, 6, 3)),
    101: ("bottleneck", (3, 4, 23, 3)),
}
CLASSES = 3


class _Basic(nn.Module):
    expansion = 1

    def __init__(self, cin: int, width: int, stride: int, dilation: int) -> None:
        super().__init__()
        cout = width * self.expansion
        self.conv1 = nn.Conv2d(cin, width, 3, stride, dilation, dilation, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, cout, 3, 1, dilation, dilation, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.skip = _shortcut(cin, cout, stride)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.bn1(self.conv1(x)))
        return F.relu(self.bn2(self.conv2(y)) + self.skip(x))


class _Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, cin: int, width: int, stride: int, dilation: int) -> None:
        super().__init__()
        cout = width * self.expansion
        self.conv1 = nn.Conv2d(cin, width, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, width, 3, stride, dilation, dilation, bias=False)
        self.bn2 = nn.BatchNorm2d(width)
        self.conv3 = nn.Conv2d(width, cout, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(cout)
        self.skip = _shortcut(cin, cout, stride)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.bn1(self.conv1(x)))
        y = F.relu(self.bn2(self.conv2(y)))
        return F.relu(self.bn3(self.conv3(y)) + self.skip(x))


def _shortcut(cin: int, cout: int, stride: int) -> nn.Module:
    if stride == 1 and cin == cout:
        return nn.Identity()
    return nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))


class ResNetTrunk(nn.Module):
    """ResNet-18/50/101 features at 1/16 of the input (the last stage dilated, not strided)."""

    def __init__(self, depth: int) -> None:
        super().__init__()
        kind, counts = BLOCKS[depth]
        block = _Basic if kind == "basic" else _Bottleneck
        self.stem = nn.Sequential(
            nn.Conv2d(3, 64, 7, 2, 3, bias=False),
            nn.BatchNorm2d(64),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(3, 2, 1),
        )
        layers, cin = [], 64
        for i, (width, count) in enumerate(zip((64, 128, 256, 512), counts, strict=True)):
            stride, dilation = (1, 1) if i == 0 else ((1, 2) if i == 3 else (2, 1))
            for j in range(count):
                layers.append(block(cin, width, stride if j == 0 else 1, dilation))
                cin = width * block.expansion
        self.layers = nn.Sequential(*layers)
        self.channels = cin
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.layers(self.stem(x))


class TwoStreamFCN(nn.Module):
    """(B, 3, H, W) colour and (B, 3, H, W) depth -> (B, 3, H, W) class logits."""

    def __init__(self, depth: int = 18) -> None:
        super().__init__()
        self.depth = depth
        self.color = ResNetTrunk(depth)
        self.height = ResNetTrunk(depth)
        c = self.color.channels * 2
        self.head = nn.Sequential(
            nn.Conv2d(c, 256, 1),
            nn.BatchNorm2d(256),
            nn.ReLU(inplace=True),
            nn.Conv2d(256, CLASSES, 1),
        )

    def forward(self, color: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        features = torch.cat([self.color(color), self.height(depth)], dim=1)
        logits = self.head(features)
        return F.interpolate(logits, size=color.shape[-2:], mode="bilinear", align_corners=False)


def parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
