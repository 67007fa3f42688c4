"""Pure rigid-body helpers. Points are (N, 3) float arrays in metres; transforms are 4x4 `T_a_b`
mapping coordinates in frame b to frame a; quaternions are (x, y, z, w)."""

import numpy as np
from scipy.spatial.transform import Rotation


def transform_points(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Points (N, 3) in frame b -> frame a."""
    return transform_columns(T_a_b, np.ascontiguousarray(points_b.T))


def transform_columns(T_a_b: np.ndarray, columns_b: np.ndarray) -> np.ndarray:
    """Points given as (3, N) rows of x, y and z in frame b -> (N, 3) in frame a: what
    transform_points gives, for coordinates computed one axis at a time (a depth image's),
    without stacking them into points first."""
    return _rotated(T_a_b, columns_b, shift=True)


def rotate_vectors(T_a_b: np.ndarray, vectors_b: np.ndarray) -> np.ndarray:
    """Directions (N, 3) in frame b -> frame a (rotation only)."""
    return _rotated(T_a_b, np.ascontiguousarray(vectors_b.T), shift=False)


def transformed_axis(T_a_b: np.ndarray, points_b: np.ndarray, axis: int) -> np.ndarray:
    """(N,) coordinate `axis` of the points in frame a: transform_points' column to the bit
    (the same products and sums in the same order), at a third of its cost."""
    x, y, z = points_b[:, 0], points_b[:, 1], points_b[:, 2]
    return _coordinate(T_a_b, axis, x, y, z, shift=True)


def _rotated(T_a_b: np.ndarray, columns: np.ndarray, shift: bool) -> np.ndarray:
    """R v (+ t) of N vectors given as (3, N) contiguous coordinate rows, returned as (N, 3),
    one output coordinate at a time (`_coordinate`).

    Not a matrix product: a BLAS call on N x 3 data wakes BLAS threads that then compete with
    open3d's for the cores (measured: the outlier stage ran 1.6x slower); and 2.2x faster than
    broadcasting (N, 1) by (3,) rows on 300 000 points, whose inner loops are 3 long.
    """
    out = np.empty(columns.shape, dtype=np.result_type(columns, T_a_b))
    for j in range(3):
        _coordinate(T_a_b, j, columns[0], columns[1], columns[2], shift, out=out[j])
    return out.T


def _coordinate(
    T_a_b: np.ndarray,
    j: int,
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    shift: bool,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Coordinate j of R (x, y, z) (+ t) for N vectors given by their (N,) coordinates:
    ((x R_j0 + y R_j1) + z R_j2) (+ t_j), summed in that order, so that every function here
    gives the same numbers to the bit."""
    R = T_a_b[:3, :3]
    out = np.multiply(x, R[j, 0], out=out)
    out += y * R[j, 1]
    out += z * R[j, 2]
    if shift:
        out += T_a_b[j, 3]
    return out


def along(vectors: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(N,) components of (N, 3) vectors along a (3,) direction (no BLAS, see rotate_vectors)."""
    return np.einsum("ij,j->i", vectors, axis)


def in_box(points: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Indices of the (N, 3) points with low <= point <= high on every axis (ascending). One
    axis at a time, each on the points the last left: 8 times faster than comparing all three
    columns of a 300 000-point cloud, which is mostly outside the box."""
    index = np.flatnonzero((points[:, 2] >= low[2]) & (points[:, 2] <= high[2]))
    for axis in (0, 1):
        column = points[index, axis]
        index = index[(column >= low[axis]) & (column <= high[axis])]
    return index


def outside_balls(points: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(N,) bool: True where a point (N, 3) lies outside every ball (centres (A, 3), radii
    (A,), one frame, metres); a point on a ball's surface is inside."""
    squared = ((points[:, None, :] - centres[None, :, :]) ** 2).sum(axis=-1)
    return (squared > radii[None, :] ** 2).all(axis=1)


def invert(T_a_b: np.ndarray) -> np.ndarray:
    """T_a_b -> T_b_a for a rigid transform."""
    R, t = T_a_b[:3, :3], T_a_b[:3, 3]
    T = np.eye(4)
    T[:3, :3] = R.T
    T[:3, 3] = -R.T @ t
    return T


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 from a 3x3 rotation and a translation (3,)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def rotation_z(angle_rad: float) -> np.ndarray:
    """3x3 rotation about z by `angle_rad`."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def quaternion_xyzw(R: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (x, y, z, w) of a 3x3 rotation, w >= 0."""
    q = Rotation.from_matrix(R).as_quat()
    return -q if q[3] < 0 else q


def rotation_from_quaternion(q_xyzw: np.ndarray) -> np.ndarray:
    """3x3 rotation of a (4,) quaternion (x, y, z, w); normalized first."""
    return Rotation.from_quat(q_xyzw).as_matrix()


def rotation_angle_rad(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle (radians) of the relative rotation between two 3x3 rotations."""
    cos = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


def is_rigid(T: np.ndarray, tol: float = 1e-3) -> bool:
    """True for a finite 4x4 with an orthonormal, right-handed rotation and last row [0 0 0 1]."""
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return False
    R = T[:3, :3]
    return (
        np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=tol)
        and np.abs(R).max() <= 1.0 + tol  # a rotation's entries are; and R.T @ R cannot overflow
        and np.allclose(R.T @ R, np.eye(3), atol=tol)
        and np.linalg.det(R) > 0
    )


def project(
    K: np.ndarray, T_world_camera: np.ndarray, points_world: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) pixel coordinates of (N, 3) world points in a pinhole camera, and (N,) their
    depth along its optical axis (m); the pixels mean nothing where the depth is not positive."""
    p = transform_points(invert(T_world_camera), points_world)
    z = p[:, 2]
    safe = np.where(np.abs(z) > 1e-12, z, 1.0)
    uv = np.stack([K[0, 0] * p[:, 0] / safe + K[0, 2], K[1, 1] * p[:, 1] / safe + K[1, 2]], axis=1)
    return uv, z
