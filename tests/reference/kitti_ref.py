"""Loop reference for the KITTI velodyne ground-truth depth map (docs: KITTI data, Evaluation).

Written point by point from the protocol text (monodepth2's ``generate_depth_map``: x_velo >= 0,
P_rect · R_rect_00 · T_velo_to_cam, u = round(u) - 1, in-bounds, smallest value per pixel,
negatives to 0), independently of the vectorised code in examples/kitti/formats.py.
"""

from __future__ import annotations

import numpy as np


def depth_map_ref(points: np.ndarray, P_rect: np.ndarray, R_rect_00: np.ndarray,
                  R_velo: np.ndarray, T_velo: np.ndarray, H: int, W: int,
                  vel_depth: bool) -> np.ndarray:
    depth = np.zeros((H, W))
    seen = np.zeros((H, W), bool)
    for x, y, z in np.asarray(points, np.float64)[:, :3]:
        if x < 0:
            continue
        cam0 = R_velo @ np.array([x, y, z]) + T_velo
        rect = R_rect_00 @ cam0
        h = P_rect @ np.array([rect[0], rect[1], rect[2], 1.0])
        if h[2] == 0:
            continue
        u = np.round(h[0] / h[2]) - 1
        v = np.round(h[1] / h[2]) - 1
        if not (0 <= u < W and 0 <= v < H):
            continue
        value = x if vel_depth else h[2]
        iu, iv = int(u), int(v)
        if not seen[iv, iu] or value < depth[iv, iu]:
            depth[iv, iu] = value
            seen[iv, iu] = True
    depth[depth < 0] = 0
    return depth
