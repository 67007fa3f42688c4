"""Evaluation: the paper's precision metrics, scoring methods on test sets, reports, the GCN vs FCN
benchmark."""
