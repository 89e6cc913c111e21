"""Plain NumPy references for geomloss.se3 (float64, loops over the batch, textbook formulas).

Written independently of the torch code: Rodrigues from the unit axis, the logarithm through
``arccos`` / ``arcsin`` and, near pi, the eigenvector of the symmetric part (``numpy.linalg.eigh``),
``V`` from its textbook coefficients and ``V^-1 t`` by ``numpy.linalg.solve``, inverses by
``numpy.linalg.inv``, Euler angles as the product of three elementary rotations.
Every function takes a batch ``(..., k)`` array and loops over the flattened batch.
"""

from __future__ import annotations

import numpy as np

from tests.reference.common import hat, rodrigues


def _batched(fn, x: np.ndarray, event_in: int, event_out: tuple[int, ...]) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    batch = x.shape[: x.ndim - event_in]
    flat = x.reshape((-1,) + x.shape[x.ndim - event_in :])
    out = np.stack([fn(e) for e in flat]) if len(flat) else np.zeros((0,) + event_out)
    return out.reshape(batch + event_out)


hat1 = hat


def _so3_exp1(w: np.ndarray) -> np.ndarray:
    theta = float(np.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2))
    if theta < 1e-6:
        # I + K + K^2/2 (the next terms are O(theta^3) ~ 1e-18).
        K = hat(w)
        return np.eye(3) + K + 0.5 * K @ K
    return rodrigues(w)


def so3_exp_ref(w: np.ndarray) -> np.ndarray:
    return _batched(_so3_exp1, w, 1, (3, 3))


def _so3_log1(R: np.ndarray) -> np.ndarray:
    c = (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0
    c = min(1.0, max(-1.0, c))
    s = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    sn = float(np.linalg.norm(s))
    if c >= 0.9:
        # theta = asin |s| (accurate for small angles where arccos is not).
        if sn == 0.0:
            return np.zeros(3)
        return np.arcsin(sn) / sn * s
    if c > -0.9:
        theta = np.arccos(c)
        return theta / np.sin(theta) * s
    # Near pi: the rotation axis is the eigenvector of the symmetric part with eigenvalue 1.
    vals, vecs = np.linalg.eigh(0.5 * (R + R.T))
    n = vecs[:, int(np.argmax(vals))]
    if n @ s < 0:
        n = -n
    theta = np.pi - np.arcsin(min(1.0, sn))
    return theta * n


def so3_log_ref(R: np.ndarray) -> np.ndarray:
    return _batched(_so3_log1, R, 2, (3,))


def _V1(w: np.ndarray) -> np.ndarray:
    theta = float(np.linalg.norm(w))
    K = hat1(w)
    if theta < 1e-2:
        b = 0.5 - theta**2 / 24 + theta**4 / 720
        c = 1.0 / 6 - theta**2 / 120 + theta**4 / 5040
    else:
        # 1 - cos = 2 sin^2(theta/2) avoids the cancellation (the reference must beat float64 eps).
        b = 2 * np.sin(theta / 2) ** 2 / theta**2
        c = (theta - np.sin(theta)) / theta**3
    return np.eye(3) + b * K + c * K @ K


def _se3_exp1(xi: np.ndarray) -> np.ndarray:
    rho, w = xi[:3], xi[3:]
    T = np.eye(4)
    T[:3, :3] = _so3_exp1(w)
    T[:3, 3] = _V1(w) @ rho
    return T


def se3_exp_ref(xi: np.ndarray) -> np.ndarray:
    return _batched(_se3_exp1, xi, 1, (4, 4))


def _se3_log1(T: np.ndarray) -> np.ndarray:
    w = _so3_log1(T[:3, :3])
    rho = np.linalg.solve(_V1(w), T[:3, 3])
    return np.concatenate([rho, w])


def se3_log_ref(T: np.ndarray) -> np.ndarray:
    return _batched(_se3_log1, T, 2, (6,))


def se3_inverse_ref(T: np.ndarray) -> np.ndarray:
    return _batched(np.linalg.inv, T, 2, (4, 4))


def transform_points_ref(T: np.ndarray, X: np.ndarray) -> np.ndarray:
    """T (..., 4, 4) and X (..., N, 3) with broadcasting leading dims."""
    T = np.asarray(T, dtype=np.float64)
    X = np.asarray(X, dtype=np.float64)
    batch = np.broadcast_shapes(T.shape[:-2], X.shape[:-2])
    T = np.broadcast_to(T, batch + (4, 4)).reshape(-1, 4, 4)
    Xb = np.broadcast_to(X, batch + X.shape[-2:]).reshape((-1,) + X.shape[-2:])
    out = np.zeros_like(Xb)
    for b in range(Xb.shape[0]):
        for i in range(Xb.shape[1]):
            p = np.append(Xb[b, i], 1.0)
            out[b, i] = (T[b] @ p)[:3]
    return out.reshape(batch + X.shape[-2:])


def _euler1(a: np.ndarray) -> np.ndarray:
    x, y, z = a
    Rx = np.array([[1, 0, 0], [0, np.cos(x), -np.sin(x)], [0, np.sin(x), np.cos(x)]])
    Ry = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
    Rz = np.array([[np.cos(z), -np.sin(z), 0], [np.sin(z), np.cos(z), 0], [0, 0, 1]])
    return Rx @ Ry @ Rz


def euler_to_matrix_ref(a: np.ndarray) -> np.ndarray:
    return _batched(_euler1, a, 1, (3, 3))


def _matrix_to_euler1(R: np.ndarray) -> np.ndarray:
    # R = Rx Ry Rz: R[0, 2] = sin y, R[1, 2] = -sin x cos y, R[2, 2] = cos x cos y,
    # R[0, 1] = -cos y sin z, R[0, 0] = cos y cos z.
    y = np.arcsin(min(1.0, max(-1.0, R[0, 2])))
    x = np.arctan2(-R[1, 2], R[2, 2])
    z = np.arctan2(-R[0, 1], R[0, 0])
    return np.array([x, y, z])


def matrix_to_euler_ref(R: np.ndarray) -> np.ndarray:
    return _batched(_matrix_to_euler1, R, 2, (3,))


def _pose_vec1(v: np.ndarray, rotation: str) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = _so3_exp1(v[3:]) if rotation == "axis_angle" else _euler1(v[3:])
    T[:3, 3] = v[:3]
    return T


def pose_vec_to_matrix_ref(v: np.ndarray, rotation: str = "axis_angle") -> np.ndarray:
    return _batched(lambda e: _pose_vec1(e, rotation), v, 1, (4, 4))


def matrix_to_pose_vec_ref(T: np.ndarray, rotation: str = "axis_angle") -> np.ndarray:
    def one(T1: np.ndarray) -> np.ndarray:
        R = T1[:3, :3]
        r = _so3_log1(R) if rotation == "axis_angle" else _matrix_to_euler1(R)
        return np.concatenate([T1[:3, 3], r])

    return _batched(one, T, 2, (6,))


def triplet_pose_ref(T_12: np.ndarray, T_32: np.ndarray) -> np.ndarray:
    """T_31 = T_32 @ inv(T_12) for one or a broadcast batch of poses."""
    T_12 = np.asarray(T_12, dtype=np.float64)
    T_32 = np.asarray(T_32, dtype=np.float64)
    return T_32 @ np.linalg.inv(T_12)
