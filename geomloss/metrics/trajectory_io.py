"""Readers and writers for the trajectory files people exchange: KITTI and TUM.

* **KITTI** (``poses/XX.txt``, also what most odometry tools write): one pose a line, 12 numbers,
  the row-major 3×4 ``[R | t]`` of the camera-to-world pose ``T_w_i`` (no timestamps; the line
  index is the frame index).
* **TUM** (TUM RGB-D benchmark): one pose a line, ``timestamp tx ty tz qx qy qz qw``, the
  camera-to-world pose with a unit quaternion in Hamilton convention, scalar *last*; lines
  starting with ``#`` are comments.

Readers return NumPy float64 arrays of ``(N, 4, 4)`` poses; malformed input raises
`TrajectoryFormatError` (a ``ValueError``) whose message starts with ``file:line:``.
Writers use Python's shortest round-trip float formatting, so reading back what was written
gives the same numbers (bit-exact for KITTI; TUM to ~1e-16 through the quaternion).
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
import torch

__all__ = ["TrajectoryFormatError", "read_kitti", "write_kitti", "read_tum", "write_tum"]

PathLike = str | os.PathLike


class TrajectoryFormatError(ValueError):
    """A trajectory file is malformed; the message names the file and the (1-based) line.

    Example:
        >>> import tempfile, pathlib
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "poses.txt"
        >>> _ = path.write_text("1 0 0 0 0 1 0 0 0 0 1")   # 11 numbers, not 12
        >>> try:
        ...     read_kitti(path)
        ... except TrajectoryFormatError as error:
        ...     print(str(error).split(":")[-2].strip())
        1
    """


def _rows(path: PathLike, comments: bool) -> list[tuple[int, list[str]]]:
    """Non-blank (and, optionally, non-comment) lines of a text file with 1-based numbers."""
    out = []
    with open(path, encoding="utf-8") as f:
        for lineno, line in enumerate(f, start=1):
            text = line.strip()
            if not text or (comments and text.startswith("#")):
                continue
            out.append((lineno, text.replace(",", " ").split()))
    if not out:
        raise TrajectoryFormatError(f"{os.fspath(path)}: no poses found (empty file)")
    return out


def _numbers(path: PathLike, lineno: int, fields: list[str], expected: int) -> list[float]:
    name = os.fspath(path)
    if len(fields) != expected:
        raise TrajectoryFormatError(
            f"{name}:{lineno}: expected {expected} numbers, got {len(fields)}"
        )
    values = []
    for f in fields:
        try:
            v = float(f)
        except ValueError:
            msg = f"{name}:{lineno}: cannot parse {f!r} as a number"
            raise TrajectoryFormatError(msg) from None
        if not math.isfinite(v):
            raise TrajectoryFormatError(f"{name}:{lineno}: non-finite value {f!r}")
        values.append(v)
    return values


def _poses_array(poses: Any, name: str = "poses") -> np.ndarray:
    if isinstance(poses, torch.Tensor):
        poses = poses.detach().cpu().double().numpy()
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 3 or p.shape[-1] != 4 or p.shape[-2] not in (3, 4):
        raise ValueError(f"{name}: expected shape (N, 4, 4) or (N, 3, 4), got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError(f"{name}: expected finite values, got NaN or Inf")
    return p


def read_kitti(path: PathLike) -> np.ndarray:
    """Read a KITTI trajectory (12 numbers a line, row-major 3×4 camera-to-world).

    Args:
        path: the text file.

    Returns:
        Poses ``(N, 4, 4)`` NumPy float64, bottom row ``[0, 0, 0, 1]``.

    Raises:
        TrajectoryFormatError: a line without exactly 12 numbers, an unparsable or non-finite
            number (the message names the file and line), or no poses at all.

    Example:
        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "poses.txt")
        >>> _ = open(path, "w").write("1 0 0 0 0 1 0 0 0 0 1 0\\n1 0 0 0 0 1 0 0 0 0 1 2.5\\n")
        >>> read_kitti(path)[:, 2, 3]
        array([0. , 2.5])
    """
    rows = _rows(path, comments=True)
    out = np.zeros((len(rows), 4, 4))
    out[:, 3, 3] = 1.0
    for i, (lineno, fields) in enumerate(rows):
        out[i, :3, :] = np.reshape(_numbers(path, lineno, fields, 12), (3, 4))
    return out


def write_kitti(path: PathLike, poses: Any) -> None:
    """Write poses as a KITTI trajectory (12 numbers a line, row-major 3×4).

    Args:
        path: the output file (overwritten).
        poses: ``(N, 4, 4)`` or ``(N, 3, 4)`` camera-to-world poses (NumPy or torch).

    Example:
        >>> import os, tempfile, numpy as np
        >>> path = os.path.join(tempfile.mkdtemp(), "poses.txt")
        >>> write_kitti(path, np.tile(np.eye(4), (2, 1, 1)))
        >>> print(open(path).readline().strip())
        1.0 0.0 0.0 0.0 0.0 1.0 0.0 0.0 0.0 0.0 1.0 0.0
    """
    p = _poses_array(poses)
    with open(path, "w", encoding="utf-8") as f:
        for T in p:
            f.write(" ".join(repr(float(v)) for v in T[:3, :].ravel()) + "\n")


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)`` (Hamilton) to a rotation matrix."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix to a unit quaternion ``(x, y, z, w)`` with ``w ≥ 0`` (Shepperd's method:
    divide by the largest of the four candidates, so no precision is lost near 180°)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    k = int(np.argmax([tr, R[0, 0], R[1, 1], R[2, 2]]))
    if k == 0:
        s = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4]
    elif k == 1:
        s = 2.0 * math.sqrt(max(1.0 + R[0, 0] - R[1, 1] - R[2, 2], 0.0))
        q = [s / 4, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif k == 2:
        s = 2.0 * math.sqrt(max(1.0 - R[0, 0] + R[1, 1] - R[2, 2], 0.0))
        q = [(R[0, 1] + R[1, 0]) / s, s / 4, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(max(1.0 - R[0, 0] - R[1, 1] + R[2, 2], 0.0))
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, s / 4, (R[1, 0] - R[0, 1]) / s]
    qa = np.asarray(q)
    qa /= np.linalg.norm(qa)
    return -qa if qa[3] < 0 else qa


def read_tum(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM trajectory (``timestamp tx ty tz qx qy qz qw`` a line, ``#`` comments).

    Quaternions are normalised (files often carry a few digits only); a quaternion of norm
    below 1e-6 is an error.

    Args:
        path: the text file.

    Returns:
        ``(timestamps (N,), poses (N, 4, 4))``, NumPy float64, camera-to-world.

    Raises:
        TrajectoryFormatError: a line without exactly 8 numbers, an unparsable or non-finite
            number, a zero quaternion (the message names the file and line), or no poses.

    Example:
        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "traj.tum")
        >>> _ = open(path, "w").write("# t x y z qx qy qz qw\\n0.5 1 2 3 0 0 0 1\\n")
        >>> t, T = read_tum(path)
        >>> t, T[0, :3, 3]
        (array([0.5]), array([1., 2., 3.]))
    """
    rows = _rows(path, comments=True)
    stamps = np.zeros(len(rows))
    out = np.zeros((len(rows), 4, 4))
    out[:, 3, 3] = 1.0
    for i, (lineno, fields) in enumerate(rows):
        v = _numbers(path, lineno, fields, 8)
        q = np.asarray(v[4:8])
        n = float(np.linalg.norm(q))
        if n < 1e-6:
            raise TrajectoryFormatError(
                f"{os.fspath(path)}:{lineno}: quaternion (qx qy qz qw) has norm {n:g}, "
                "not a rotation"
            )
        stamps[i] = v[0]
        out[i, :3, :3] = _quat_to_matrix(q / n)
        out[i, :3, 3] = v[1:4]
    return stamps, out


def write_tum(path: PathLike, timestamps: Any, poses: Any) -> None:
    """Write a TUM trajectory (``timestamp tx ty tz qx qy qz qw`` a line, ``w ≥ 0``).

    Args:
        path: the output file (overwritten).
        timestamps: ``(N,)`` seconds.
        poses: ``(N, 4, 4)`` or ``(N, 3, 4)`` camera-to-world poses (NumPy or torch); the
            rotation blocks must be rotations.

    Example:
        >>> import os, tempfile, numpy as np
        >>> path = os.path.join(tempfile.mkdtemp(), "traj.tum")
        >>> write_tum(path, [0.0], np.eye(4)[None])
        >>> print(open(path).read().strip())
        0.0 0.0 0.0 0.0 0.0 0.0 0.0 1.0
    """
    p = _poses_array(poses)
    if isinstance(timestamps, torch.Tensor):
        timestamps = timestamps.detach().cpu().double().numpy()
    t = np.asarray(timestamps, dtype=np.float64)
    if t.shape != (p.shape[0],):
        raise ValueError(f"timestamps: expected shape ({p.shape[0]},) as poses, got {t.shape}")
    with open(path, "w", encoding="utf-8") as f:
        for ti, T in zip(t, p, strict=True):
            q = _matrix_to_quat(T[:3, :3])
            vals = [ti, *T[:3, 3], *q]
            f.write(" ".join(repr(float(v)) for v in vals) + "\n")
