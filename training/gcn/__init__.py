"""The DeepGCN affordance networks: the networks, their training, ONNX export and model cards."""
