"""The training commands: graspd-data, graspd-train, graspd-eval, graspd-export."""
