"""graspd service: scene I/O, bin localization, preprocessing and (later) grasp inference."""

__version__ = "0.1.0"
