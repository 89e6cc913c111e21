"""The ray caster of :mod:`examples.kitti.synthetic`: camera views, LiDAR scans, camera response.

Vectorised NumPy: per-pixel rays against the ground plane and the oriented boxes of a
:class:`~examples.kitti.synthetic.scene.Scene` at time ``t`` (ray/plane and ray/slab tests, no
meshes), textures looked up trilinearly with each pixel's footprint; the 64-beam LiDAR is cast
in the same scene; :func:`camera_response` turns radiance into 8-bit pixels (gain, vignetting,
shading, noise).
"""

from __future__ import annotations

import numpy as np

from examples.kitti.synthetic.scene import Boxes, Scene

# ---------------------------------------------------------------------------------------------
# ray casting
# ---------------------------------------------------------------------------------------------

_EPS = np.float32(1e-9)


def _slab(o: np.ndarray, d: list[np.ndarray], half: np.ndarray) -> np.ndarray:
    """Entry parameter of rays ``o + t d`` (box frame) into an axis-aligned box; inf if none.

    Rays starting inside a box do not hit it (the camera is never inside geometry)."""
    tn = tf = None
    for k in range(3):
        dk = d[k]
        # A zero component would give 0 * inf = nan; nudging it keeps the slab test exact
        # for every ray that is not parallel to within 1e-9.
        inv = np.float32(1.0) / np.where(np.abs(dk) < _EPS, _EPS, dk)
        a = (np.float32(-half[k] - o[k])) * inv
        b = (np.float32(half[k] - o[k])) * inv
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        tn = lo if tn is None else np.maximum(tn, lo)
        tf = hi if tf is None else np.minimum(tf, hi)
    return np.where((tn <= tf) & (tn > 1e-3), tn, np.float32(np.inf))


def _box_corners(b: Boxes) -> np.ndarray:
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    return b.centre[:, None, :] + np.einsum("nij,nkj->nki", b.rot, signs[None] * b.half[:, None])


def _surface(scene: Scene, boxes: Boxes, ids: np.ndarray, p: np.ndarray, dirs: np.ndarray,
             dist: np.ndarray, pix_angle: float, s_hint: float) -> tuple[np.ndarray, np.ndarray]:
    """Albedo (n, 3) and Lambert factor n.L (n,) of ground (id -1) and box (id >= 0) hits.

    ``p`` (n, 3) are float32 world points, ``dirs`` unit ray directions, ``dist`` the range; the
    texture footprint is ``dist * pix_angle / |cos(incidence)|`` with the obliquity capped at 3
    (isotropic mip-mapping would blur grazing road texture away entirely otherwise)."""
    n = len(ids)
    # Work in id-sorted order, where every surface is one contiguous slice (views, no scatter).
    order = np.argsort(ids.astype(np.int16), kind="stable")
    ks = ids[order]
    p, dirs = p[order], dirs[order]
    tex = np.empty(n, np.int64)
    u = np.empty(n, np.float32)
    v = np.empty(n, np.float32)
    cos = np.empty(n, np.float32)
    ndl = np.empty(n, np.float32)
    cuts = np.concatenate([[0], np.flatnonzero(np.diff(ks)) + 1, [n]])
    sun = scene.sun.astype(np.float32)
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        sl = slice(int(a), int(b))
        k = int(ks[a])
        if k == -1:   # ground: texture in road coordinates
            s, d = scene.road.curvilinear(p[sl, 0], p[sl, 1], s_hint)
            tex[sl] = scene.ground_tex
            u[sl] = s
            v[sl] = np.float32(12.8) - d
            cos[sl] = np.abs(dirs[sl, 2])
            ndl[sl] = sun[2]
            continue
        R = boxes.rot[k].astype(np.float32)
        half = boxes.half[k].astype(np.float32)
        loc = (p[sl] - boxes.centre[k].astype(np.float32)) @ R
        axis = np.argmax(np.abs(loc) / half, axis=1)
        r = np.arange(b - a)
        sign = np.sign(loc[r, axis])
        normal = R.T[axis] * sign[:, None]
        # Face coordinates (m): along / across for the sides, height measured from the ground
        # so that the bottom row of a facade tile sits on the street.
        uu = np.where(axis == 0, loc[:, 1] + half[1], loc[:, 0] + half[0])
        hgt = loc[:, 2] + np.float32(boxes.centre[k, 2])
        vv = np.where(axis == 2, loc[:, 1] + half[1] + np.float32(boxes.tex_off[k, 1]), -hgt)
        tex[sl] = boxes.tex[k]
        u[sl] = uu + np.float32(boxes.tex_off[k, 0])
        v[sl] = vv
        cos[sl] = np.abs(np.einsum("ni,ni->n", normal, dirs[sl]))
        ndl[sl] = normal @ sun
    foot = dist[order] * np.float32(pix_angle) / np.maximum(cos, np.float32(1 / 3))
    albedo = np.empty((n, 3), np.float32)
    albedo[order] = scene.bank.sample(tex, u, v, foot)
    lam = np.empty(n, np.float32)
    lam[order] = np.maximum(ndl, 0.0)
    return albedo, lam


AMBIENT, DIFFUSE = 0.55, 0.6
NEAR = 0.05
_EDGES = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]


def render_view(scene: Scene, t: float, T_w_c: np.ndarray, K: np.ndarray, H: int, W: int,
                s_hint: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render a pinhole view (x right, y down, z forward) at time ``t``.

    Returns radiance (H, W, 3) float32, depth (H, W) float32 = camera z of the first hit (0 for
    sky) and a bool mask of pixels that see a moving car."""
    R = T_w_c[:3, :3].astype(np.float32)
    o = T_w_c[:3, 3]
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    xn = ((np.arange(W) - cx) / fx).astype(np.float32)
    yn = ((np.arange(H) - cy) / fy).astype(np.float32)
    # Ray directions with camera z = 1, so the ray parameter is the depth z.
    dw = [R[k, 0] * xn[None, :] + (R[k, 1] * yn[:, None] + R[k, 2]) for k in range(3)]
    with np.errstate(divide="ignore"):
        tg = np.where(dw[2] < -1e-6, np.float32(-o[2]) / dw[2], np.float32(np.inf))
    zbuf = tg.astype(np.float32)
    ids = np.where(np.isfinite(zbuf), -1, -2).astype(np.int32)

    boxes = scene.boxes_at(t)
    pc_all = (_box_corners(boxes) - o) @ T_w_c[:3, :3]       # (n, 8, 3) camera frame
    zc = pc_all[..., 2]
    zmin, zmax = zc.min(1), zc.max(1)
    cand = np.flatnonzero((zmax > NEAR) & (zmin < 220.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        uu = fx * pc_all[..., 0] / zc + cx
        vv = fy * pc_all[..., 1] / zc + cy
    # Front to back, so that a box hidden behind nearer geometry is skipped (occlusion test
    # below); boxes straddling the near plane come first.
    for i in cand[np.argsort(zmin[cand], kind="stable")]:
        if zmin[i] >= NEAR:
            u, v = uu[i], vv[i]
        else:   # clip the box against the near plane for a tight screen rectangle
            pc, z = pc_all[i], zc[i]
            q = [pc[z >= NEAR]]
            for a, b in _EDGES:
                if (z[a] < NEAR) != (z[b] < NEAR):
                    q.append((pc[a] + (NEAR - z[a]) / (z[b] - z[a]) * (pc[b] - pc[a]))[None])
            q = np.concatenate(q)
            u, v = fx * q[:, 0] / q[:, 2] + cx, fy * q[:, 1] / q[:, 2] + cy
        x0, x1 = max(0, int(np.floor(u.min()))), min(W, int(np.ceil(u.max())) + 1)
        y0, y1 = max(0, int(np.floor(v.min()))), min(H, int(np.ceil(v.max())) + 1)
        if x0 >= x1 or y0 >= y1:
            continue
        sub = zbuf[y0:y1, x0:x1]
        if sub.max() < zmin[i]:   # every pixel already sees something nearer than the box
            continue
        Rb = boxes.rot[i]
        M = (Rb.T @ T_w_c[:3, :3]).astype(np.float32)
        ol = Rb.T @ (o - boxes.centre[i])
        dl = [M[k, 0] * xn[None, x0:x1] + (M[k, 1] * yn[y0:y1, None] + M[k, 2]) for k in range(3)]
        th = _slab(ol, dl, boxes.half[i])
        upd = th < sub
        sub[upd] = th[upd]
        ids[y0:y1, x0:x1][upd] = i

    radiance = np.empty((H, W, 3), np.float32)
    flat = ids.ravel()
    dirs = np.stack([d.ravel() for d in dw], 1)
    hit = np.flatnonzero(flat >= -1)
    zf = zbuf.ravel()
    dh = dirs[hit]
    norm = np.sqrt(np.einsum("ni,ni->n", dh, dh))
    p = o.astype(np.float32) + dh * zf[hit, None]
    alb, ndl = _surface(scene, boxes, flat[hit], p, dh / norm[:, None], zf[hit] * norm,
                        1.0 / fx, s_hint)
    rad = radiance.reshape(-1, 3)
    rad[hit] = alb * (AMBIENT + DIFFUSE * ndl)[:, None]
    sky = np.flatnonzero(flat == -2)
    if len(sky):
        us = dirs[sky]
        us = us / np.linalg.norm(us, axis=1, keepdims=True)
        az = np.arctan2(us[:, 1], us[:, 0]) + np.float32(np.pi)
        el = np.arcsin(np.clip(us[:, 2], -1, 1))
        rad[sky] = 1.15 * scene.bank.sample(np.full(len(sky), scene.sky_tex),
                                            az.astype(np.float32), (1.37 - el).astype(np.float32),
                                            np.full(len(sky), 1.0 / fx, np.float32))
    depth = np.where(ids >= -1, zbuf, 0.0).astype(np.float32)
    moving = np.zeros(H * W, bool)
    mb = flat >= 0
    moving[mb] = boxes.moving[flat[mb]]
    return radiance, depth, moving.reshape(H, W)


def cast_lidar(scene: Scene, t: float, T_w_v: np.ndarray, elevation: np.ndarray,
               n_azimuth: int, max_range: float, s_hint: float) -> np.ndarray:
    """Simulate a spinning multi-beam LiDAR: returns (n, 4) float32 rows (x, y, z, reflectance)
    in the sensor frame (x forward, y left, z up), one return per beam and azimuth step."""
    Rv = T_w_v[:3, :3]
    o = T_w_v[:3, 3]
    az = -np.pi + (np.arange(n_azimuth) + 0.5) * (2 * np.pi / n_azimuth)
    ce, se = np.cos(elevation)[:, None], np.sin(elevation)[:, None]
    ca, sa = np.cos(az)[None, :], np.sin(az)[None, :]
    dv = [(ce * ca).astype(np.float32), (ce * sa).astype(np.float32),
          (se * np.ones_like(ca)).astype(np.float32)]
    R32 = Rv.astype(np.float32)
    dw = [R32[k, 0] * dv[0] + R32[k, 1] * dv[1] + R32[k, 2] * dv[2] for k in range(3)]
    with np.errstate(divide="ignore"):
        zbuf = np.where(dw[2] < -1e-6, np.float32(-o[2]) / dw[2], np.float32(np.inf))
    zbuf = zbuf.astype(np.float32)
    ids = np.where(np.isfinite(zbuf), -1, -2).astype(np.int32)
    boxes = scene.boxes_at(t)
    corners = _box_corners(boxes)
    rel = boxes.centre - o
    radius = np.linalg.norm(boxes.half, axis=1)
    cand = np.nonzero(np.linalg.norm(rel, axis=1) - radius < max_range)[0]
    step = 2 * np.pi / n_azimuth
    pv_all = (corners - o) @ Rv                             # (n, 8, 3) sensor frame
    rng_min = np.maximum(np.linalg.norm(rel, axis=1) - radius, 0.0)
    el_desc = np.all(np.diff(elevation) <= 0)
    for i in cand[np.argsort(rng_min[cand], kind="stable")]:
        pv = pv_all[i]
        cv_ = (boxes.centre[i] - o) @ Rv
        rows = slice(None)
        if np.hypot(cv_[0], cv_[1]) <= np.hypot(boxes.half[i, 0], boxes.half[i, 1]) + 0.1:
            cols = slice(None)
        else:
            a_c = np.arctan2(cv_[1], cv_[0])
            da = np.angle(np.exp(1j * (np.arctan2(pv[:, 1], pv[:, 0]) - a_c)))
            j0 = int(np.floor((a_c + da.min() + np.pi) / step)) - 1
            j1 = int(np.ceil((a_c + da.max() + np.pi) / step)) + 1
            cols = np.arange(j0, j1 + 1) % n_azimuth
            if el_desc:
                # Beams whose elevation can meet the box: its sensor-frame z range (linear, so
                # bounded by the corners) over its horizontal distance range (not attained at
                # corners in general, so bounded through the centre and the footprint radius).
                hc = np.hypot(cv_[0], cv_[1])
                rxy = np.hypot(boxes.half[i, 0], boxes.half[i, 1])
                dmin, dmax = max(hc - rxy, 0.1), hc + rxy
                zlo, zhi = pv[:, 2].min(), pv[:, 2].max()
                el_hi = np.arctan2(zhi, dmin if zhi > 0 else dmax)
                el_lo = np.arctan2(zlo, dmin if zlo < 0 else dmax)
                r0 = np.searchsorted(-elevation, -el_hi - 1e-3)
                r1 = np.searchsorted(-elevation, -el_lo + 1e-3)
                if r0 >= r1:
                    continue
                rows = slice(r0, r1)
        sub = zbuf[rows][:, cols]
        if sub.size == 0 or sub.max() < rng_min[i]:
            continue
        Rb = boxes.rot[i]
        M = (Rb.T @ Rv).astype(np.float32)
        ol = Rb.T @ (o - boxes.centre[i])
        d0, d1, d2 = dv[0][rows][:, cols], dv[1][rows][:, cols], dv[2][rows][:, cols]
        dl = [M[k, 0] * d0 + M[k, 1] * d1 + M[k, 2] * d2 for k in range(3)]
        th = _slab(ol, dl, boxes.half[i])
        ids_sub = ids[rows][:, cols]
        upd = th < sub
        sub[upd] = th[upd]
        ids_sub[upd] = i
        zbuf[rows, cols] = sub
        ids[rows, cols] = ids_sub
    ok = (ids >= -1) & (zbuf < max_range)
    r = zbuf[ok]
    pts_v = np.stack([d[ok] * r for d in dv], 1)
    unit_w = np.stack([d[ok] for d in dw], 1)
    p = (o + unit_w * r[:, None]).astype(np.float32)
    alb, _ = _surface(scene, boxes, ids[ok], p, unit_w, r, 0.003, s_hint)
    refl = np.clip(alb @ np.array([0.3, 0.5, 0.2], np.float32), 0, 1)
    return np.concatenate([pts_v, refl[:, None]], 1).astype(np.float32)


def camera_response(radiance: np.ndarray, gain: float, vignette: np.ndarray,
                    noise: np.ndarray | None, shading: np.ndarray | None = None) -> np.ndarray:
    """Exposure ``gain``, vignetting (H, W), an optional further multiplicative ``shading``
    (H, W) (exposure ramps, light blobs), sensor noise, clipping -> uint8 (H, W, 3)."""
    if shading is None:
        img = radiance * (gain * vignette)[..., None]
    else:
        img = radiance * (gain * vignette * shading)[..., None]
    if noise is not None:
        img += noise
    return (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
