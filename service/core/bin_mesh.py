"""A container given as a mesh of its inner surfaces (odd bins, compartments, fixtures), as the
samples localization registers in place of the box model."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BinMesh:
    """Points sampled on a container's inner surfaces, in the bin frame: origin at the centre of
    the inner floor, x along the length, z up, metres."""

    points: np.ndarray
    """(M, 3) metres, bin frame."""
    normals: np.ndarray
    """(M, 3) unit normals facing into the container (where a camera sees them from)."""
    source: str
    """The mesh file, for messages."""

    @property
    def size_m(self) -> tuple[float, float, float]:
        """The inner box it spans: (length, width, height) about the origin."""
        x, y = np.abs(self.points[:, :2]).max(axis=0)
        return float(2 * x), float(2 * y), float(self.points[:, 2].max())
