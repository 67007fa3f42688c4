"""graspd: RGB-D scenes of a bin in, ranked 6-DoF suction and two-finger grasps out.

Layers, each importing only those before it: core (scene format, geometry, settings, errors),
perception (bin localization and preprocessing), grasping (networks, baseline, grasp poses),
api (wire messages), serve (HTTP and gRPC); client and cli at the edges (docs/architecture.md).
"""
