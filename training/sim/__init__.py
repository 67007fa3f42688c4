"""Simulated bin scenes: the part catalogue, MuJoCo physics, the ray-cast renderer."""
