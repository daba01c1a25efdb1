"""Frames of the clouds: the z-up convention, turning a file of another up axis onto it, camera poses.

Every cloud, mesh and pose of this project is z-up (against gravity), metres; camera poses are
camera-to-world in the OpenCV convention (x right, y down, z forward). Pure numpy (+ scipy).
"""

from __future__ import annotations

import numpy as np

__all__ = ["UP_AXES", "look_at", "rotate_points", "up_rotation"]


UP_AXES: dict[str, tuple[float, float, float]] = {
    "z": (0.0, 0.0, 1.0), "-z": (0.0, 0.0, -1.0), "y": (0.0, 1.0, 0.0), "-y": (0.0, -1.0, 0.0),
    "x": (1.0, 0.0, 0.0), "-x": (-1.0, 0.0, 0.0),
}  # fmt: skip
"""A cloud file's up direction (against gravity) -> that axis in the file's frame."""


def up_rotation(up: str) -> np.ndarray:
    """(3, 3) rotation (det +1) taking a cloud whose up direction is the axis `up` (`UP_AXES`) into the
    project's z-up frame: ``xyz_z_up = xyz @ R.T``."""
    if up not in UP_AXES:
        raise ValueError(f"up axis must be one of {', '.join(UP_AXES)} (--up also takes auto), got {up!r}")
    if up == "z":
        return np.eye(3)
    if up == "-z":
        return np.diag([1.0, -1.0, -1.0])  # a half turn about x
    from scipy.spatial.transform import Rotation

    rot, _ = Rotation.align_vectors([[0.0, 0.0, 1.0]], [UP_AXES[up]])
    return np.round(rot.as_matrix())  # a signed permutation: exact, so a turned cloud keeps its bits


def rotate_points(points: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """`points` (M, 3+) with xyz turned by `rot` (3, 3); the other columns (rgb) unchanged."""
    out = np.array(points, copy=True)
    out[:, :3] = (np.asarray(points[:, :3], np.float64) @ rot.T).astype(out.dtype)
    return out


def look_at(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera-to-world (4, 4) pose in the OpenCV convention (x right, y down, z forward) looking at target."""
    z = np.asarray(target, float) - np.asarray(position, float)
    z /= np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0])
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:  # looking straight up/down
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, position
    return pose
