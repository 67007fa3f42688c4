"""graspd training: scene generation, datasets, model training and evaluation."""
