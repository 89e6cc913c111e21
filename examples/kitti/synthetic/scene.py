"""The procedural street of :mod:`examples.kitti.synthetic`: textures, road, boxes, traffic.

The world frame is East-North-Up (metres, z up) with the ground plane at ``z = 0``. The scene is
a curved road (a centreline given by its curvature as a function of arclength), an infinite
textured ground plane whose texture lives in road coordinates ``(s, d)`` (arclength, signed
lateral offset, ``d > 0`` to the left), and oriented boxes: buildings, poles, parked cars and
cars that drive along the lanes. Everything is rendered analytically (ray/plane and ray/slab
tests, no meshes). Aliasing is kept in check by trilinear mip-mapped texture filtering with the
per-pixel footprint; geometric edges are not super-sampled.

:func:`build_scene` draws one street from a random generator; :mod:`.render` casts rays into it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np

# ---------------------------------------------------------------------------------------------
# textures
# ---------------------------------------------------------------------------------------------


def _periodic_noise(rng: np.random.Generator, h: int, w: int, cell: float) -> np.ndarray:
    """Smooth periodic value noise of roughly ``cell`` texels correlation length, std ~ 1."""
    gh, gw = max(1, round(h / cell)), max(1, round(w / cell))
    small = rng.standard_normal((gh, gw)).astype(np.float32)
    # Wrap-pad by two cells so bicubic interpolation is periodic, then crop the middle.
    pad = np.pad(small, 2, mode="wrap")
    big = cv2.resize(pad, (round((gw + 4) * w / gw), round((gh + 4) * h / gh)),
                     interpolation=cv2.INTER_CUBIC)
    oy, ox = round(2 * h / gh), round(2 * w / gw)
    return big[oy:oy + h, ox:ox + w]


def _fbm(rng: np.random.Generator, h: int, w: int, cell: float, octaves: int) -> np.ndarray:
    """Fractal (multi-octave) periodic noise; fine octaves give SIFT its corners."""
    out = np.zeros((h, w), np.float32)
    amp, total = 1.0, 0.0
    for _ in range(octaves):
        if cell < 1.0:
            break
        out += amp * _periodic_noise(rng, h, w, cell)
        total += amp
        amp *= 0.6
        cell /= 2.0
    return out / max(total, 1e-6)


def _blobs(rng: np.random.Generator, img: np.ndarray, n: int, size: tuple[float, float],
           strength: float, px: float, colour: float = 0.15) -> None:
    """Paint ``n`` random rectangles, ellipses and strokes (sizes in metres) onto ``img``: a
    brightness change of up to ``strength`` with a tint of ``colour`` times that."""
    h, w = img.shape[:2]
    if n <= 0 or h == 0 or w == 0:
        return
    # All random parameters at once (the loop below only draws).
    kind = rng.integers(0, 3, n)
    cx, cy = rng.integers(0, w, n), rng.integers(0, h, n)
    a = np.maximum(1, (rng.uniform(*size, n) / px).astype(int))
    b = np.maximum(1, (rng.uniform(*size, n) / px).astype(int))
    off = rng.uniform(-strength, strength, (n, 1)) + colour * rng.uniform(-strength, strength,
                                                                          (n, 3))
    cols = np.clip(img[cy, cx] + off, 0, 1).tolist()
    ang = rng.uniform(0, 180, n)
    strokes = (np.cumsum(rng.normal(0, 1, (n, 5, 2)), 1) * a[:, None, None]
               + np.stack([cx, cy], -1)[:, None]).astype(np.int32)
    for k in range(n):
        col, x, y, ak, bk = cols[k], int(cx[k]), int(cy[k]), int(a[k]), int(b[k])
        if kind[k] == 0:
            cv2.rectangle(img, (x - ak, y - bk), (x + ak, y + bk), col, -1)
        elif kind[k] == 1:
            cv2.ellipse(img, (x, y), (ak, bk), float(ang[k]), 0, 360, col, -1)
        else:
            cv2.polylines(img, [strokes[k]], False, col, max(1, bk // 3))


def ground_texture(rng: np.random.Generator, px: float) -> np.ndarray:
    """Road tile in road coordinates: columns = arclength (51.2 m), rows = d from +12.8 m (top)
    to -12.8 m: asphalt, dashed centre line, lane edge lines, parking bays, kerbs, paving."""
    w, h = round(51.2 / px), round(25.6 / px)
    s = (np.arange(w, dtype=np.float32) + 0.5) * px
    d = 12.8 - (np.arange(h, dtype=np.float32) + 0.5) * px
    S, D = np.meshgrid(s, d)
    ad = np.abs(D)
    fine = _fbm(rng, h, w, 0.6 / px, 6)
    coarse = _fbm(rng, h, w, 4.0 / px, 3)
    img = np.empty((h, w, 3), np.float32)
    asphalt = 0.30 + 0.07 * fine + 0.05 * coarse
    img[...] = asphalt[..., None] * np.array([1.0, 1.0, 1.04], np.float32)
    _blobs(rng, img, int(900 * 51.2 * 25.6 / 1310), (0.05, 0.6), 0.12, px)
    # Kerb stones and paving slabs with a random tone per stone.
    tone = rng.uniform(-0.08, 0.08, 4096).astype(np.float32)
    slab_i = (np.floor(S / 0.5).astype(np.int64) * 7919 + np.floor(D / 0.5).astype(np.int64)) % 4096
    paving = 0.52 + tone[slab_i] + 0.06 * fine
    joint = (np.mod(S, 0.5) < px * 1.2) | (np.mod(D, 0.5) < px * 1.2)
    paving = np.where(joint, paving - 0.15, paving)
    side = ad > 6.25
    img[side] = (paving[side, None] * np.array([1.02, 1.0, 0.95], np.float32))
    kerb = (ad > 6.0) & (ad <= 6.25)
    kerb_i = np.floor(S / 0.9).astype(np.int64) % 4096
    img[kerb] = (0.62 + tone[kerb_i][kerb] + 0.05 * fine[kerb])[:, None]
    _blobs(rng, img, 250, (0.05, 0.3), 0.15, px)   # stains, chewing gum, leaves
    # Markings are painted last so they stay crisp; worn by multiplicative noise.
    paint = 0.80 + 0.08 * fine
    centre = (ad < 0.075) & (np.mod(S, 6.4) < 3.0)
    edge = np.abs(ad - 3.5) < 0.06
    bay = (ad > 3.5) & (ad < 6.0) & (np.mod(S, 6.4) < 0.1)
    for m in (centre, edge, bay):
        img[m] = paint[m, None]
    # Irregular white arrows / symbols in the lanes: random thick strokes.
    for _ in range(6):
        cx, cy = int(rng.integers(0, w)), int(h / 2 + rng.choice([-1, 1]) * 1.75 / px)
        pts = np.cumsum(rng.normal(0, 0.4 / px, (4, 2)), 0) + (cx, cy)
        cv2.polylines(img, [pts.astype(np.int32)], False, (0.8, 0.8, 0.8), max(1, round(0.1 / px)))
    return np.clip(img, 0, 1)


def facade_texture(rng: np.random.Generator, px: float) -> np.ndarray:
    """20.48 m x 10.24 m facade tile: plaster or brick, four storeys of irregular windows,
    shop fronts and doors at street level, pipes and posters. Row 0 is the top."""
    w, h = round(20.48 / px), round(10.24 / px)
    X, Y = np.meshgrid((np.arange(w) + 0.5) * px, (np.arange(h) + 0.5) * px)
    palette = np.array([[0.80, 0.74, 0.62], [0.62, 0.62, 0.60], [0.62, 0.34, 0.26],
                        [0.86, 0.84, 0.80], [0.78, 0.62, 0.38], [0.50, 0.52, 0.56],
                        [0.70, 0.50, 0.42], [0.55, 0.60, 0.52]], np.float32)
    base = np.clip(palette[rng.integers(len(palette))] * rng.uniform(0.8, 1.1), 0, 1)
    fine = _fbm(rng, h, w, 0.5 / px, 6)
    img = np.clip(base + 0.10 * fine[..., None], 0, 1).astype(np.float32)
    if rng.random() < 0.5:   # brick: per-brick tone, offset rows, dark mortar
        bh, bw = 0.08, 0.25
        row = np.floor(Y / bh).astype(np.int64)
        col = np.floor(X / bw + 0.5 * (row % 2)).astype(np.int64)
        tone = rng.uniform(-0.12, 0.12, 8192).astype(np.float32)
        img = img + tone[(row * 131 + col) % 8192][..., None]
        mortar = (np.mod(Y, bh) < max(px, 0.015)) | (np.mod(X / bw + 0.5 * (row % 2), 1.0) * bw
                                                        < max(px, 0.015))
        img[mortar] = img[mortar] * 0.55 + 0.25
    _blobs(rng, img, 60, (0.05, 0.4), 0.12, px)
    storey, bay = 2.56, 2.56
    glass_base = rng.uniform(0.08, 0.25, 3)
    frame = np.clip(base + rng.uniform(0.1, 0.3), 0, 1)
    for fy in range(4):
        y_top = fy * storey
        ground_floor = fy == 3
        for fx in range(8):
            if not ground_floor and rng.random() < 0.12:
                continue
            ww = rng.uniform(0.9, 1.6) if not ground_floor else rng.uniform(1.4, 2.3)
            wh = rng.uniform(1.1, 1.6) if not ground_floor else rng.uniform(1.8, 2.3)
            x0 = fx * bay + (bay - ww) / 2 + rng.uniform(-0.1, 0.1)
            y0 = y_top + (storey - wh) / 2 + (0.15 if ground_floor else rng.uniform(-0.1, 0.1))
            if ground_floor:
                y0 = y_top + storey - wh - 0.02
            a, b = (int(x0 / px), int(y0 / px)), (int((x0 + ww) / px), int((y0 + wh) / px))
            fw = max(1, round(0.08 / px))
            cv2.rectangle(img, (a[0] - fw, a[1] - fw), (b[0] + fw, b[1] + fw),
                          tuple(float(c) for c in frame), -1)
            glass = np.clip(glass_base + rng.uniform(-0.05, 0.1, 3), 0, 1)
            cv2.rectangle(img, a, b, tuple(float(c) for c in glass), -1)
            # Reflections and curtains make every window different.
            sub = img[a[1]:b[1], a[0]:b[0]]
            if sub.size:
                _blobs(rng, sub, 3, (0.05, 0.35), 0.25, px)
                if rng.random() < 0.5:   # mullion
                    m = sub.shape[1] // 2
                    sub[:, max(0, m - fw // 2):m + fw // 2 + 1] = frame
    # Drain pipes and posters.
    for _ in range(2):
        x = int(rng.integers(0, w))
        img[:, x:x + max(1, round(0.1 / px))] = rng.uniform(0.2, 0.6)
    for _ in range(4):
        x0, y0 = int(rng.integers(0, w)), int(h - rng.uniform(1.0, 2.4) / px)
        pw, ph = int(rng.uniform(0.4, 1.0) / px), int(rng.uniform(0.5, 1.2) / px)
        poster = img[y0:y0 + ph, x0:x0 + pw]
        poster[...] = rng.uniform(0.1, 0.95, 3)
        _blobs(rng, poster, 8, (0.03, 0.2), 0.5, px, colour=1.0)
    return np.clip(img, 0, 1)


def car_texture(rng: np.random.Generator, px: float, glass: bool,
                grey: bool = False) -> np.ndarray:
    """5.12 m x 2.56 m painted (or glass, or grey metal) panel with stickers, dirt and edges."""
    w, h = round(5.12 / px), round(2.56 / px)
    fine = _fbm(rng, h, w, 0.3 / px, 5)
    if grey:
        img = np.clip(0.45 + 0.08 * fine[..., None] + np.zeros(3), 0, 1).astype(np.float32)
        _blobs(rng, img, 30, (0.02, 0.1), 0.3, px)
    elif glass:
        col = rng.uniform(0.05, 0.18, 3)
        img = np.clip(col + 0.06 * fine[..., None], 0, 1).astype(np.float32)
        _blobs(rng, img, 12, (0.05, 0.4), 0.3, px)     # reflections
    else:
        col = rng.uniform(0.1, 0.9, 3)
        img = np.clip(col + 0.05 * fine[..., None], 0, 1).astype(np.float32)
        _blobs(rng, img, 25, (0.02, 0.15), 0.35, px, colour=0.5)   # dirt, stickers, lights
        for _ in range(3):
            y = int(rng.integers(0, h))
            img[y:y + max(1, round(0.03 / px))] *= 0.5
    return img


def sky_texture(rng: np.random.Generator, rad: float) -> np.ndarray:
    """Sky over azimuth [-pi, pi) (columns) and elevation from 1.37 rad (row 0) to -0.2 rad."""
    w, h = round(2 * np.pi / rad), round(1.57 / rad)
    el = 1.37 - (np.arange(h) + 0.5) * rad
    t = np.clip(el / 1.0, 0, 1)[:, None, None]
    horizon = np.array([0.85, 0.88, 0.92], np.float32)
    zenith = np.array([0.35, 0.52, 0.85], np.float32)
    img = (horizon * (1 - t) + zenith * t) * np.ones((1, w, 1), np.float32)
    clouds = np.clip(_fbm(rng, h, w, 40, 5) * 1.5 + 0.2, 0, 1)[..., None]
    return np.clip(img * (1 - clouds) + 0.95 * clouds, 0, 1).astype(np.float32)


class TextureBank:
    """All textures in one flat array with mip pyramids; trilinear, wrap-around sampling."""

    def __init__(self) -> None:
        self._images: list[tuple[list[np.ndarray], float]] = []

    def add(self, img: np.ndarray, texel: float) -> int:
        """Add an (h, w, 3) float image whose texels are ``texel`` units wide; returns its id."""
        levels = [img.astype(np.float32)]
        while min(levels[-1].shape[:2]) >= 8:
            a = levels[-1]
            levels.append(cv2.resize(a, (a.shape[1] // 2, a.shape[0] // 2),
                                     interpolation=cv2.INTER_AREA))
        self._images.append((levels, texel))
        return len(self._images) - 1

    def finalize(self) -> None:
        self.levels = [lv for lv, _ in self._images]
        self.nlev = np.array([len(lv) for lv in self.levels], np.int64)
        self.texel = np.array([t for _, t in self._images], np.float32)
        del self._images

    def sample(self, tex: np.ndarray, u: np.ndarray, v: np.ndarray,
               footprint: np.ndarray) -> np.ndarray:
        """Colours (n, 3) of textures ``tex`` (n,) at (u, v) (texture units, u along columns,
        v along rows), trilinearly filtered for a pixel footprint of ``footprint`` units.

        Pixels are grouped by (texture, mip level) with one radix sort, and each group is
        sampled with ``cv2.remap`` (bilinear, wrap-around), the fastest bilinear gather here."""
        n = len(tex)
        out = np.empty((n, 3), np.float32)
        if n == 0:
            return out
        lev = np.log2(np.maximum(footprint / self.texel[tex], 1e-6))
        lev = np.clip(lev, 0.0, (self.nlev[tex] - 1).astype(np.float32))
        l0 = np.floor(lev).astype(np.int16)
        key = tex.astype(np.int16) * 32 + l0
        order = np.argsort(key, kind="stable")    # radix sort on int16
        ks = key[order]
        cuts = np.concatenate([[0], np.flatnonzero(np.diff(ks)) + 1, [n]])
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            idx = order[a:b]
            t, l = divmod(int(ks[a]), 32)
            ui, vi = u[idx], v[idx]
            res = []
            for lv in (l, min(l + 1, int(self.nlev[t]) - 1)):
                img = self.levels[t][lv]
                scale = float(self.texel[t]) * 2.0 ** lv
                h, w = img.shape[:2]
                mx = np.mod(ui / np.float32(scale) - np.float32(0.5), np.float32(w))
                my = np.mod(vi / np.float32(scale) - np.float32(0.5), np.float32(h))
                m = len(idx)
                cols = 4096 if m > 4096 else m
                rows = -(-m // cols)
                pad = rows * cols - m
                if pad:
                    mx = np.concatenate([mx, np.zeros(pad, np.float32)])
                    my = np.concatenate([my, np.zeros(pad, np.float32)])
                r = cv2.remap(img, mx.reshape(rows, cols), my.reshape(rows, cols),
                              cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
                res.append(r.reshape(-1, 3)[:m])
            f = (lev[idx] - l)[:, None]
            out[idx] = res[0] + (res[1] - res[0]) * f
        return out


# ---------------------------------------------------------------------------------------------
# geometry
# ---------------------------------------------------------------------------------------------


def rot_z(a: float | np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(c), np.ones_like(c)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1),
                     np.stack([z, z, o], -1)], -2)


@dataclass
class Road:
    """Centreline sampled every ``ds`` metres of arclength: positions and heading."""

    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray

    def at(self, s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centreline x, y and heading at arclength ``s`` (linear interpolation, clamped)."""
        return (np.interp(s, self.s, self.x), np.interp(s, self.s, self.y),
                np.interp(s, self.s, self.heading))

    def __post_init__(self) -> None:
        c, sn = np.cos(self.heading), np.sin(self.heading)
        self._tab = [a.astype(np.float32) for a in (self.x, self.y, c, sn)]
        self._ds = float(self.s[1] - self.s[0])

    def _frame32(self, s: np.ndarray) -> list[np.ndarray]:
        """x, y, cos(heading), sin(heading) at ``s`` (float32, uniform-grid lookup: no search,
        no trigonometry; cos / sin interpolated linearly are within 1e-6 of unit length)."""
        j = np.clip((s - np.float32(self.s[0])) * np.float32(1.0 / self._ds), 0.0,
                    np.float32(len(self.s) - 1.001))
        i = j.astype(np.int32)
        f = j - i
        return [t[i] + (t[i + 1] - t[i]) * f for t in self._tab]

    def curvilinear(self, px: np.ndarray, py: np.ndarray,
                    s_hint: float) -> tuple[np.ndarray, np.ndarray]:
        """Road coordinates (s, d) of float32 ground points by foot-point iteration from
        ``s_hint``. Each step moves s by the along-track offset; it contracts while
        |d| x curvature < 1 (radii >= 45 m, |d| <= 30 m here): 3 steps reach << 1 mm near the
        camera, where texture detail is visible."""
        cx, cy, th = self.at(s_hint)
        s = np.float32(s_hint) + (px - np.float32(cx)) * np.float32(np.cos(th)) \
            + (py - np.float32(cy)) * np.float32(np.sin(th))
        for _ in range(3):
            x, y, c, sn = self._frame32(s)
            s = s + (px - x) * c + (py - y) * sn
        x, y, c, sn = self._frame32(s)
        return s, (py - y) * c - (px - x) * sn


@dataclass
class Boxes:
    """Oriented boxes in world coordinates (box frame: x along, y left, z up)."""

    centre: np.ndarray      # (n, 3)
    rot: np.ndarray         # (n, 3, 3) world_from_box
    half: np.ndarray        # (n, 3)
    tex: np.ndarray         # (n,) texture id
    tex_off: np.ndarray     # (n, 2) texture offsets (m)
    moving: np.ndarray      # (n,) bool

    @staticmethod
    def concat(parts: list[Boxes]) -> Boxes:
        return Boxes(*(np.concatenate([getattr(p, f) for p in parts], 0)
                       for f in ("centre", "rot", "half", "tex", "tex_off", "moving")))


def _car_boxes(x: np.ndarray, y: np.ndarray, heading: np.ndarray, paint: np.ndarray,
               glass: np.ndarray, tex_off: np.ndarray, moving: bool) -> Boxes:
    """Two boxes per car (body and cabin) at ground positions (x, y) with ``heading``."""
    n = len(x)
    R = rot_z(heading)
    fwd = R[:, :, 0]
    body_c = np.stack([x, y, np.full(n, 0.75)], -1)
    cabin_c = body_c - 0.25 * fwd + np.array([0.0, 0.0, 0.6])
    centre = np.concatenate([body_c, cabin_c])
    half = np.concatenate([np.tile([2.1, 0.9, 0.45], (n, 1)), np.tile([1.15, 0.8, 0.3], (n, 1))])
    return Boxes(centre, np.concatenate([R, R]), half, np.concatenate([paint, glass]),
                 np.concatenate([tex_off, tex_off[::-1]]), np.full(2 * n, moving))


@dataclass
class MovingCars:
    s0: np.ndarray
    speed: np.ndarray       # signed: > 0 drives along +s
    lane: np.ndarray        # lateral offset d
    paint: np.ndarray
    glass: np.ndarray
    tex_off: np.ndarray

    FIELDS = ("s0", "speed", "lane", "paint", "glass", "tex_off")

    def select(self, keep: np.ndarray) -> MovingCars:
        return MovingCars(*(getattr(self, f)[keep] for f in self.FIELDS))


@dataclass
class Scene:
    road: Road
    static: Boxes
    cars: MovingCars
    bank: TextureBank
    ground_tex: int
    sky_tex: int
    sun: np.ndarray
    paints: tuple[int, ...] = ()    # the texture indices a moving car's body / glass draws from
    glass: tuple[int, ...] = ()
    n_static: int = field(init=False)

    def __post_init__(self) -> None:
        self.n_static = len(self.static.tex)

    def boxes_at(self, t: float) -> Boxes:
        c = self.cars
        s = c.s0 + c.speed * t
        x, y, th = self.road.at(s)
        x = x - np.sin(th) * c.lane
        y = y + np.cos(th) * c.lane
        th = th + np.where(c.speed < 0, np.pi, 0.0)
        return Boxes.concat([self.static, _car_boxes(x, y, th, c.paint, c.glass, c.tex_off, True)])


CAR_MODES = ("default", "none", "many")


def build_scene(rng: np.random.Generator, s_min: float, s_max: float, turns: list[tuple],
                texel_scale: float, ego_s: np.ndarray, ego_t: np.ndarray,
                cars: str = "default", car_rng: np.random.Generator | None = None) -> Scene:
    """Random street: road with the given ``turns`` [(centre s, width, curvature)], buildings,
    poles, parked cars and moving cars (two ahead in the ego lane, oncoming ones).

    ``cars`` sets the moving traffic: ``"default"``; ``"none"`` (no moving car at all);
    ``"many"`` (two more cars in front of every default car, at its speed: 3x as many cars in
    both lanes, see :func:`_platoons`). ``rng`` draws the same values in every mode (the rest
    of the scene and the drive stay the same); the extra cars of ``"many"`` come from
    ``car_rng``. The pieces draw from ``rng`` in a fixed order (road, textures, the two sides
    of the street, traffic, sun): the scene of a seed never changes."""
    road = _road(rng, s_min, s_max, turns)
    tex = _textures(rng, texel_scale)
    static = Boxes.concat([b for side in (-1.0, 1.0)
                           for b in _street_side(rng, road, side, s_min, s_max, tex)])
    movers = _traffic(rng, ego_s, ego_t, tex.paints, tex.glass)
    az = rng.uniform(-np.pi, np.pi)
    sun = np.array([np.cos(0.6) * np.cos(az), np.cos(0.6) * np.sin(az), np.sin(0.6)])
    movers = _car_mode(movers, cars, car_rng, tex.paints, tex.glass)
    return Scene(road, static, movers, tex.bank, tex.ground, tex.sky, sun, tuple(tex.paints),
                 tuple(tex.glass))


def with_traffic(scene: Scene, rng: np.random.Generator, ego_s: np.ndarray, ego_t: np.ndarray,
                 cars: str = "default", car_rng: np.random.Generator | None = None) -> Scene:
    """``scene``'s street with new moving traffic for another drive (``ego_s``, ``ego_t``) through
    it, drawn as :func:`build_scene` draws it (``cars``, ``car_rng`` likewise): the cars ahead
    of the ego vehicle stay ahead of *this* drive."""
    paints, glass = list(scene.paints), list(scene.glass)
    movers = _traffic(rng, ego_s, ego_t, paints, glass)
    return replace(scene, cars=_car_mode(movers, cars, car_rng, paints, glass))


def _car_mode(movers: MovingCars, cars: str, car_rng: np.random.Generator | None,
              paints: list[int], glass: list[int]) -> MovingCars:
    if cars == "none":
        return movers.select(np.zeros(len(movers.s0), bool))
    if cars == "many":
        if car_rng is None:
            raise ValueError('cars="many" needs car_rng')
        return _platoons(car_rng, movers, paints, glass)
    if cars != "default":
        raise ValueError(f"cars: expected one of {CAR_MODES}, got {cars!r}")
    return movers


def _road(rng: np.random.Generator, s_min: float, s_max: float, turns: list[tuple]) -> Road:
    """The centreline: curvature a sum of Gaussian ``turns`` in arclength, integrated from a
    random heading, with arclength 0 at the origin."""
    ds = 0.25
    s = np.arange(s_min, s_max + ds, ds)
    kappa = np.zeros_like(s)
    for m, wdt, k in turns:
        kappa += k * np.exp(-(((s - m) / wdt) ** 2))
    heading0 = rng.uniform(-np.pi, np.pi)
    heading = heading0 + np.concatenate([[0.0], np.cumsum((kappa[1:] + kappa[:-1]) / 2 * ds)])
    i0 = np.searchsorted(s, 0.0)
    heading -= heading[i0] - heading0
    x = np.concatenate([[0.0], np.cumsum(np.cos((heading[1:] + heading[:-1]) / 2) * ds)])
    y = np.concatenate([[0.0], np.cumsum(np.sin((heading[1:] + heading[:-1]) / 2) * ds)])
    x, y = x - x[i0], y - y[i0]
    return Road(s, x, y, heading)


@dataclass
class _Textures:
    """The street's textures in one bank: their indices by use."""

    bank: TextureBank
    ground: int
    facades: list[int]
    paints: list[int]
    glass: list[int]
    pole: int
    sky: int


def _textures(rng: np.random.Generator, texel_scale: float) -> _Textures:
    """Ground, 6 facades, 6 car paints, 2 glass, a pole grey and the sky (texel size grows with
    ``texel_scale``, i.e. for smaller images)."""
    bank = TextureBank()
    px = 0.025 * texel_scale
    ground = bank.add(ground_texture(rng, px), px)
    facades = [bank.add(facade_texture(rng, 0.02 * texel_scale), 0.02 * texel_scale)
               for _ in range(6)]
    paints = [bank.add(car_texture(rng, 0.02 * texel_scale, False), 0.02 * texel_scale)
              for _ in range(6)]
    glass = [bank.add(car_texture(rng, 0.02 * texel_scale, True), 0.02 * texel_scale)
             for _ in range(2)]
    pole = bank.add(car_texture(rng, 0.02 * texel_scale, False, grey=True), 0.02 * texel_scale)
    sky_rad = 2 * np.pi / 1024 * min(texel_scale, 2.0)
    sky = bank.add(sky_texture(rng, sky_rad), sky_rad)
    bank.finalize()
    return _Textures(bank, ground, facades, paints, glass, pole, sky)


def _place(road: Road, sv: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World ``(x, y, heading)`` of road coordinates (arclength ``sv``, lateral offset ``d``)."""
    cx, cy, th = road.at(sv)
    return cx - np.sin(th) * d, cy + np.cos(th) * d, th


def _street_side(rng: np.random.Generator, road: Road, side: float, s_min: float, s_max: float,
                 tex: _Textures) -> list[Boxes]:
    """One side of the street (``side`` -1 right, +1 left): buildings oriented with the road at
    their middle, street poles on the pavement, parked cars in the parking lane."""
    cur = s_min
    bs, bd, bh = [], [], []
    while cur < s_max:
        width = rng.uniform(6.0, 18.0)
        bs.append(cur + width / 2)
        setback = rng.uniform(8.5, 11.0)
        depth = rng.uniform(8.0, 14.0)
        bd.append((side * (setback + depth / 2), width / 2, depth / 2))
        bh.append(rng.uniform(6.0, 18.0) / 2)
        cur += width + (0.0 if rng.random() < 0.5 else rng.uniform(1.0, 6.0))
    bs_, bd_, hgt = np.array(bs), np.array(bd), np.array(bh)
    bx, by, th = _place(road, bs_, bd_[:, 0])
    n = len(bs_)
    buildings = Boxes(np.stack([bx, by, hgt], -1), rot_z(th),
                      np.stack([bd_[:, 1], bd_[:, 2], hgt], -1),
                      rng.choice(tex.facades, n), rng.uniform(0, 20, (n, 2)), np.zeros(n, bool))
    # Street poles (lamps / signs) on the pavement.
    ps = np.arange(s_min, s_max, 1.0)[::1]
    ps = ps[rng.random(len(ps)) < 1.0 / 18.0]
    px_, py_, pth = _place(road, ps, np.full(len(ps), side * 6.6))
    n = len(ps)
    poles = Boxes(np.stack([px_, py_, np.full(n, 2.5)], -1), rot_z(pth),
                  np.tile([0.09, 0.09, 2.5], (n, 1)), np.full(n, tex.pole),
                  rng.uniform(0, 5, (n, 2)), np.zeros(n, bool))
    # Parked cars in the parking lane.
    cs, cur = [], s_min
    while cur < s_max:
        if rng.random() < 0.6:
            cs.append(cur + rng.uniform(-0.3, 0.3))
        cur += rng.uniform(5.5, 7.5)
    cs_ = np.array(cs)
    n = len(cs_)
    cx, cy, cth = _place(road, cs_, side * rng.uniform(4.6, 4.9, n))
    cth = cth + rng.normal(0, 0.03, n) + (np.pi if side > 0 else 0.0) * (rng.random(n) < 0.5)
    parked = _car_boxes(cx, cy, cth, rng.choice(tex.paints, n), rng.choice(tex.glass, n),
                        rng.uniform(0, 5, (n, 2)), False)
    return [buildings, poles, parked]


def _traffic(rng: np.random.Generator, ego_s: np.ndarray, ego_t: np.ndarray,
             paints: list[int], glass: list[int]) -> MovingCars:
    """Moving cars: one or two ahead in the ego lane (kept >= 9 m ahead at all times) and
    oncoming cars in the other lane, over the whole drive."""
    duration = max(float(ego_t[-1] - ego_t[0]), 1e-3)
    mean_v = float(ego_s[-1] - ego_s[0]) / duration
    s0, v, lane = [], [], []
    ahead = ego_s[0] + rng.uniform(12.0, 22.0)
    need = np.max((ego_s[1:] + 9.0 - ahead) / np.maximum(ego_t[1:] - ego_t[0], 1e-3)) \
        if len(ego_s) > 1 else mean_v
    s0.append(ahead)
    v.append(max(need, mean_v) + rng.uniform(0.3, 1.5))
    lane.append(-1.75)
    s0.append(ahead + rng.uniform(25.0, 40.0))
    v.append(v[0] + rng.uniform(0.0, 1.0))
    lane.append(-1.75)
    span = ego_s[-1] - ego_s[0] + 140.0
    for k in range(max(2, int(span / 45.0))):
        s0.append(ego_s[0] + 25.0 + k * 45.0 + rng.uniform(0, 20.0) + 10.0 * duration)
        v.append(-rng.uniform(7.0, 12.0))
        lane.append(1.75 + rng.uniform(-0.2, 0.2))
    n = len(s0)
    return MovingCars(np.array(s0), np.array(v), np.array(lane), rng.choice(paints, n),
                      rng.choice(glass, n), rng.uniform(0, 5, (n, 2)))


def _platoons(rng: np.random.Generator, cars: MovingCars, paints: list[int],
              glass: list[int]) -> MovingCars:
    """Two more cars in front of each moving car (in its driving direction), at its speed and
    6.5-9 m apart (centres; cars are 4.2 m long): each default car becomes the last of a platoon
    of three. In the ego lane the platoon lies beyond the car ahead (which stays >= 9 m ahead of
    the ego vehicle, so the whole platoon does); oncoming platoons extend towards the ego
    vehicle, in the other lane. A platoon spans at most 18 m, less than the 25 m by which the
    default cars of a lane start apart, and no platoon catches up with another: the second car
    ahead is at least as fast as the first, and the oncoming speeds are reordered (the same
    values) to grow in magnitude towards the ego vehicle (default traffic has oncoming cars
    that overtake, and pass through, each other on long drives)."""
    n = len(cars.s0)
    cars = cars.select(np.ones(n, bool))   # a copy
    onc = np.flatnonzero(cars.speed < 0)
    cars.speed[onc[np.argsort(cars.s0[onc])]] = np.sort(cars.speed[onc])
    ahead = np.sign(cars.speed)[:, None] * np.cumsum(rng.uniform(6.5, 9.0, (n, 2)), 1)
    s0 = cars.s0[:, None] + ahead                                                # (n, 2)
    # Oncoming ones wander +-0.15 m about the default car's lane (which is 1.75 +- 0.2 m).
    lane = cars.lane[:, None] + (cars.speed < 0)[:, None] * rng.uniform(-0.15, 0.15, (n, 2))
    m = 2 * n
    extra = MovingCars(s0.ravel(), np.repeat(cars.speed, 2), lane.ravel(), rng.choice(paints, m),
                       rng.choice(glass, m), rng.uniform(0, 5, (m, 2)))
    return MovingCars(*(np.concatenate([getattr(cars, f), getattr(extra, f)])
                        for f in MovingCars.FIELDS))
