"""Quaternion and camera maths (numpy only). Quaternions are MuJoCo's (w, x, y, z)."""

import numpy as np


def canonical_quat(quat: np.ndarray) -> np.ndarray:
    """Unit quaternion with w >= 0 (q and -q are the same rotation; this keeps the sign consistent)."""
    quat = np.asarray(quat, dtype=np.float64)
    quat = quat / np.linalg.norm(quat)
    return -quat if quat[0] < 0 else quat


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = quat
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def mat_to_quat(mat: np.ndarray) -> np.ndarray:
    """Unit quaternion (w >= 0) of a 3x3 rotation matrix (Shepperd's method)."""
    m = np.asarray(mat, dtype=np.float64)
    trace = np.trace(m)
    if trace > 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = np.empty(4)
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    return canonical_quat(np.asarray(q))


def axis_angle_quat(axis: np.ndarray, angle: float) -> np.ndarray:
    """Quaternion rotating by `angle` (rad) about `axis`."""
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b (apply b, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Rotation angle (rad) between two unit quaternions."""
    return 2.0 * float(np.arccos(min(1.0, abs(float(np.dot(a, b))))))


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation along the short arc; `t` scalar -> (4,), array (n,) -> (n, 4)."""
    t_arr = np.atleast_1d(np.asarray(t, dtype=np.float64))
    dot = float(np.dot(q0, q1))
    if dot < 0.0:
        q1, dot = -q1, -dot
    if dot > 0.9995:  # nearly parallel: normalised lerp is accurate and avoids 0/0
        out = q0[None] + t_arr[:, None] * (q1 - q0)[None]
    else:
        theta = np.arccos(dot)
        sin_theta = np.sin(theta)
        out = (np.sin((1 - t_arr) * theta)[:, None] * q0 + np.sin(t_arr * theta)[:, None] * q1) / sin_theta
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return out if np.ndim(t) else out[0]


def look_at_mat(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """MuJoCo camera rotation (columns: x right, y up, z backwards) looking from `position` at `target`
    with image right = world +x projected."""
    forward = (target - position) / np.linalg.norm(target - position)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return np.column_stack([right, up, -forward])


def intrinsics(fovy_deg: float, height: int, width: int) -> np.ndarray:
    """Pinhole matrix of a MuJoCo camera (square pixels, principal point at the image centre)."""
    f = 0.5 * height / np.tan(np.deg2rad(fovy_deg) / 2)
    return np.array([[f, 0.0, width / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]])


def project(
    points: np.ndarray, base_from_camera: np.ndarray, k: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel coordinates (u right, v down, continuous: pixel i spans [i, i+1)) of base-frame points.
    `base_from_camera` is 4x4 with OpenCV camera axes. Returns (u, v, in_front)."""
    pts = np.atleast_2d(points)
    cam = (pts - base_from_camera[:3, 3]) @ base_from_camera[:3, :3]
    z = cam[:, 2]
    safe_z = np.where(np.abs(z) < 1e-9, 1e-9, z)
    u = k[0, 0] * cam[:, 0] / safe_z + k[0, 2]
    v = k[1, 1] * cam[:, 1] / safe_z + k[1, 2]
    return u, v, z > 0


def unproject_to_plane(
    u: float, v: float, plane_z: float, base_from_camera: np.ndarray, k: np.ndarray
) -> np.ndarray:
    """Base-frame point where the ray through pixel (u, v) meets the plane z = plane_z."""
    ray_cam = np.array([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], 1.0])
    ray = base_from_camera[:3, :3] @ ray_cam
    origin = base_from_camera[:3, 3]
    s = (plane_z - origin[2]) / ray[2]
    return origin + s * ray
