"""The paper's 2D baseline: a two-stream fully convolutional ResNet, its inputs and its training."""
