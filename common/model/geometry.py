"""Rotations and rigid transforms for foot poses; quaternions in ROS order [qx, qy, qz, qw].

Every function works on a single value or on arrays (leading batch dimensions), because the planner
transforms whole batches of candidate steps at once.
"""
from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap_angle(a):
    """Angle(s) wrapped to [-pi, pi): the one wrap of the project. Plain arithmetic, so it takes a float or an
    array and the compiled kernels compile this same function (``services.planner.core.numba_math.wrap_angle``)."""
    return (a + np.pi) % TWO_PI - np.pi


def quat_from_rpy(roll, pitch, yaw) -> np.ndarray:
    """Quaternion(s) [x, y, z, w] from roll, pitch, yaw (extrinsic x-y-z, i.e. R = Rz(yaw) Ry(pitch) Rx(roll))."""
    r, p, y = (np.asarray(v, dtype=float) * 0.5 for v in (roll, pitch, yaw))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack([
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ], axis=-1)


def quat_from_yaw(yaw) -> np.ndarray:
    """Quaternion(s) of a pure rotation about z."""
    h = np.asarray(yaw, dtype=float) * 0.5
    z = np.zeros_like(h)
    return np.stack([z, z, np.sin(h), np.cos(h)], axis=-1)


def normalize_quat(q) -> np.ndarray:
    """Unit quaternion(s); raises ValueError on a zero or non-finite quaternion."""
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(q)) or np.any(n < 1e-9):
        raise ValueError("quaternion must be finite and non-zero")
    return q / n


def rpy_from_quat(q) -> np.ndarray:
    """Roll, pitch, yaw (stacked on the last axis) of quaternion(s)."""
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def yaw_from_quat(q):
    """Yaw of quaternion(s)."""
    return rpy_from_quat(q)[..., 2]


def rot_matrix_from_quat(q) -> np.ndarray:
    """3x3 rotation matrix (or a stack of them) from quaternion(s)."""
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - z * w)
    m[..., 0, 2] = 2 * (x * z + y * w)
    m[..., 1, 0] = 2 * (x * y + z * w)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - x * w)
    m[..., 2, 0] = 2 * (x * z - y * w)
    m[..., 2, 1] = 2 * (y * z + x * w)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def quat_from_rot_matrix(m) -> np.ndarray:
    """Quaternion of a single 3x3 rotation matrix (Shepperd's method, numerically stable)."""
    m = np.asarray(m, dtype=float)
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.array(q)
    return q if q[3] >= 0 else -q


def quat_multiply(a, b) -> np.ndarray:
    """Hamilton product a * b of quaternion(s)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], axis=-1)


def quat_conjugate(q) -> np.ndarray:
    """Inverse of unit quaternion(s)."""
    q = np.array(q, dtype=float)
    q[..., :3] *= -1.0
    return q


def rotate(q, v) -> np.ndarray:
    """Rotate vector(s) v by quaternion(s) q."""
    return np.einsum("...ij,...j->...i", rot_matrix_from_quat(q), np.asarray(v, dtype=float))


def compose(p1, q1, p2, q2) -> tuple[np.ndarray, np.ndarray]:
    """Pose composition T1 * T2: pose 2 given in the frame of pose 1, returned in the world frame."""
    return np.asarray(p1, dtype=float) + rotate(q1, p2), quat_multiply(q1, q2)


def inverse(p, q) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of a rigid transform."""
    qi = quat_conjugate(q)
    return -rotate(qi, p), qi


def relative(p_from, q_from, p_to, q_to) -> tuple[np.ndarray, np.ndarray]:
    """Pose ``to`` expressed in the frame of pose ``from``: inverse(from) * to."""
    pi, qi = inverse(p_from, q_from)
    return compose(pi, qi, p_to, q_to)


def rotate_2d(x, y, yaw) -> tuple[np.ndarray, np.ndarray]:
    """Rotate 2D point(s) (x, y) by yaw."""
    c, s = np.cos(yaw), np.sin(yaw)
    return c * x - s * y, s * x + c * y


def to_local_2d(x0, y0, yaw0, x, y, yaw) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Express 2D pose(s) (x, y, yaw) in the frame of pose (x0, y0, yaw0)."""
    lx, ly = rotate_2d(np.asarray(x) - x0, np.asarray(y) - y0, -np.asarray(yaw0))
    return lx, ly, wrap_angle(np.asarray(yaw) - yaw0)


def to_world_2d(x0, y0, yaw0, lx, ly, lyaw) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Express 2D pose(s) given in the frame of (x0, y0, yaw0) in the world frame."""
    dx, dy = rotate_2d(lx, ly, yaw0)
    return np.asarray(x0) + dx, np.asarray(y0) + dy, wrap_angle(np.asarray(yaw0) + lyaw)


def rp_from_normal(normal, yaw) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch that put a foot with the given yaw flat on a surface with the given unit normal(s).

    The normal is rotated into the foot's yaw frame; pitch tilts the sole about its y axis, roll about x.
    """
    n = np.asarray(normal, dtype=float)
    nx, ny = rotate_2d(n[..., 0], n[..., 1], -np.asarray(yaw))
    nz = n[..., 2]
    pitch = np.arctan2(nx, nz)
    roll = np.arctan2(-ny, np.sqrt(nx * nx + nz * nz))
    return roll, pitch


def normal_from_rpy(roll, pitch, yaw) -> np.ndarray:
    """Unit normal(s) of a sole with the given orientation (the rotated z axis)."""
    return rot_matrix_from_quat(quat_from_rpy(roll, pitch, yaw))[..., :, 2]
