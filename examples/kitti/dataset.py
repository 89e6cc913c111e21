"""A torch Dataset of prepared 3-frame snippets (the dump written by :mod:`examples.kitti.prepare`,
its layout :mod:`examples.kitti.dump`), and :func:`read_rgb`, the one image reader of the example.

Each item is a dict::

    "images"   (3, 3, H, W) float32 in [0, 1]   frames (previous, target, next), RGB
    "K"        (3, 3) float32                   intrinsics at the network resolution (cam.txt,
                                                checked: positive focal lengths, principal
                                                point inside the image, finite)
    "matches"  (2, N, 4) float32                (x_t, y_t, x_s, y_s); pair 0 = target<->previous,
                                                pair 1 = target<->next
    "valid"    (2, N) bool                      padding rows are False (and zero); so are rows
                                                with a NaN/inf coordinate in the file (warned)
    "nonfinite_matches" int                     how many valid rows were non-finite
    "seq", "frame"  str                         dump sequence folder and target frame stem
    "flipped"  bool                             whether the flip augmentation was applied
    "poses"    (3, 4, 4) float32                only if the dump has poses.txt: camera-to-world
                                                of (previous, target, next)
    "depth_gt" (1, H0, W0) float32              only if <seq>/gt/<target>.npz exists: GT depth
                                                of the target at its own resolution, 0 = no GT
    "moving_gt" (1, H0, W0) bool                likewise, if the file has a moving-object mask

``snippets.txt`` lines must name three consecutive frames (a snippet never bridges a missing
frame); a malformed line or ``cam.txt`` is a ``ValueError`` naming the file and the line.

Augmentation (training): colour jitter (brightness, contrast, saturation, hue; monodepth2's
ranges, probability 0.5) with the same factors for the three frames, so the photometric loss
compares frames that were jittered alike; and a horizontal flip (probability 0.5) that transforms
everything it touches: images, ``x -> W-1-x`` for both columns of the matches, ``cx -> W-1-cx``,
and poses ``T -> S T S`` with ``S = diag(-1, 1, 1, 1)`` (the flipped video is the video of the
mirrored world). Geometry that holds for the original holds exactly for the flipped item.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from examples.kitti.dump import Dump, drive_name, read_snippets
from examples.kitti.formats import check_camera_matrix
from geomloss.pinhole import pixel_grid
from geomloss.warp import sample

__all__ = ["SnippetDataset", "flip_snippet", "read_rgb", "read_bgr"]

_MIRROR = np.diag([-1.0, 1.0, 1.0, 1.0])


def read_bgr(path: str | os.PathLike) -> np.ndarray:
    """``cv2.imread(path)``: ``(H, W, 3)`` uint8 BGR; a missing or unreadable file is a
    ``FileNotFoundError`` naming it (OpenCV itself returns None)."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise FileNotFoundError(f"image {path} is missing or unreadable")
    return img


def read_rgb(path: str | os.PathLike, height: int, width: int) -> torch.Tensor:
    """An image file as the network sees it: RGB float32 in [0, 1], resized as prepare resizes.

    A frame of another size is resized with ``cv2.INTER_AREA`` (prepare's resize, so the
    evaluations see what training saw); a frame of the size is read as it is.

    Args:
        path: the image file (anything ``cv2.imread`` reads; BGR on disk, RGB returned).
        height: the network's input height H.
        width: the network's input width W.

    Returns:
        ``(3, H, W)`` float32 in [0, 1].

    Raises:
        FileNotFoundError: the file is missing or not an image (the message names it).

    Example:
        >>> import tempfile, pathlib
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "frame.png"
        >>> _ = cv2.imwrite(str(path), np.full((8, 12, 3), (0, 0, 255), np.uint8))  # BGR red
        >>> img = read_rgb(path, 4, 6)
        >>> img.shape, img[:, 0, 0].tolist()
        (torch.Size([3, 4, 6]), [1.0, 0.0, 0.0])
    """
    img = read_bgr(path)
    if img.shape[:2] != (height, width):
        img = cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)
    img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    return torch.from_numpy(img).permute(2, 0, 1).float().div_(255.0)


def flip_snippet(item: dict, about: str = "image_centre") -> dict:
    """Horizontally flip a snippet item (images, matches, K, poses) consistently.

    ``about="image_centre"``: with pixel centres at integers a column ``x`` goes to
    ``W - 1 - x``. The flipped images are the images of the world mirrored by
    ``S = diag(-1, 1, 1)`` taken with ``K'`` whose principal point is ``cx' = W - 1 - cx``
    (``x' = W-1-x = fx (-X)/Z + (W-1-cx)``), and a pose ``T`` of the original becomes ``S T S``.

    ``about="principal_point"``: ``x`` goes to ``2 cx - x`` (the images resampled linearly,
    edge columns repeated), so ``K`` is unchanged. A pose network sees images, not ``K``: after
    an image-centre flip the same picture of the focus of expansion means a translation
    direction that differs by ``2 (cx - (W-1)/2) / fx`` radians between flipped and unflipped
    snippets, which the network cannot tell apart (KITTI's ``cx`` is about 11 px left of the
    centre of its 1242 px: 1.7° between the two, more than the spread of a drive's directions).
    Padding rows stay zero in both.

    Example:
        >>> item = {"images": torch.zeros(3, 3, 4, 10), "K": torch.eye(3),
        ...         "matches": torch.tensor([[[1.0, 2.0, 3.0, 2.0]]] * 2),
        ...         "valid": torch.ones(2, 1, dtype=torch.bool)}
        >>> flip_snippet(item)["matches"][0, 0].tolist()
        [8.0, 2.0, 6.0, 2.0]
        >>> flip_snippet(item, "principal_point")["matches"][0, 0].tolist()  # cx = 0
        [-1.0, 2.0, -3.0, 2.0]
    """
    if about not in ("image_centre", "principal_point"):
        raise ValueError(f"about: expected 'image_centre' or 'principal_point', got {about!r}")
    out = dict(item)
    W = item["images"].shape[-1]
    K = item["K"].clone()
    m = item["matches"].clone()
    if about == "image_centre":
        out["images"] = item["images"].flip(-1)
        K[0, 2] = (W - 1) - K[0, 2]
        axis = W - 1.0
    else:
        axis = 2.0 * float(K[0, 2])
        images = item["images"]
        grid = pixel_grid(images.shape[-2], W, dtype=images.dtype, device=images.device)
        pixels = torch.stack((axis - grid[0], grid[1])).expand(len(images), 2, -1, -1)
        out["images"] = sample(images, pixels, padding="border")
    out["K"] = K
    m[..., 0] = axis - m[..., 0]
    m[..., 2] = axis - m[..., 2]
    out["matches"] = torch.where(item["valid"][..., None], m, torch.zeros_like(m))
    if "poses" in item:
        S = torch.as_tensor(_MIRROR, dtype=item["poses"].dtype)
        out["poses"] = S @ item["poses"] @ S
    for k in ("depth_gt", "moving_gt"):
        if k in item:
            # Ground truth at its own resolution W0 (nearest column; no resampling of depth):
            # the axis in its pixels, centres at integers, is 2 ((cx + 0.5) W0 / W - 0.5).
            W0 = item[k].shape[-1]
            axis0 = 2.0 * ((axis / 2 + 0.5) * W0 / W - 0.5)
            cols = (axis0 - torch.arange(W0, dtype=torch.float64)).round().clamp(0, W0 - 1)
            out[k] = item[k][..., cols.long()]
    out["flipped"] = not bool(item.get("flipped", False))
    return out


class SnippetDataset(Dataset):
    """Snippets of a prepared dump.

    Args:
        root: the dump directory (``snippets.txt``, ``<seq>/...``).
        augment: apply the training augmentation (colour jitter and, if ``flip``, the flip).
        flip: allow the horizontal flip when ``augment`` is on.
        flip_about: ``"image_centre"`` (``x -> W - 1 - x``, ``K``'s ``cx`` mirrored) or
            ``"principal_point"`` (``x -> 2 cx - x``, ``K`` unchanged); see `flip_snippet`.
        color: allow the colour jitter when ``augment`` is on.
        brightness, contrast, saturation, hue: jitter ranges (monodepth2: 0.2, 0.2, 0.2, 0.1).
        p_color, p_flip: probabilities of each augmentation.
        drives_excluded: drive names (``<date>_drive_XXXX``, with or without ``_sync``) or
            dump sequence names whose snippets are left out, e.g.
            :data:`examples.kitti.prepare.EIGEN_TEST_DRIVES` for a training set.
        seed: base seed of the augmentation generator (each item draws from
            ``seed + index`` and an epoch counter, so runs are reproducible).

    Example:
        >>> ds = SnippetDataset("/path/to/dump")  # doctest: +SKIP
        >>> ds[0]["images"].shape  # doctest: +SKIP
        torch.Size([3, 3, 128, 416])
    """

    def __init__(
        self,
        root: str | os.PathLike,
        *,
        augment: bool = True,
        flip: bool = True,
        flip_about: str = "image_centre",
        color: bool = True,
        brightness: float = 0.2,
        contrast: float = 0.2,
        saturation: float = 0.2,
        hue: float = 0.1,
        p_color: float = 0.5,
        p_flip: float = 0.5,
        drives_excluded: Iterable[str] = (),
        seed: int = 0,
    ) -> None:
        self.root = Path(root)
        self.dump = Dump(root)
        excluded = {d.removesuffix("_sync") for d in drives_excluded}
        self.snippets: list[tuple[str, tuple[str, str, str]]] = [
            (seq, frames) for seq, frames in read_snippets(self.dump.snippets)
            if seq not in excluded and drive_name(seq) not in excluded
        ]
        self.augment, self.flip, self.color = augment, flip, color
        if flip_about not in ("image_centre", "principal_point"):
            raise ValueError("flip_about: expected 'image_centre' or 'principal_point', "
                             f"got {flip_about!r}")
        self.flip_about = flip_about
        self.jitter = (brightness, contrast, saturation, hue)
        self.p_color, self.p_flip = p_color, p_flip
        self.seed = seed
        self.epoch = 0
        self._K: dict[str, np.ndarray] = {}
        self._poses: dict[str, dict[str, np.ndarray] | None] = {}
        self._warned: set[Path] = set()

    def __len__(self) -> int:
        return len(self.snippets)

    def set_epoch(self, epoch: int) -> None:
        """Change the augmentation draws (call once per epoch)."""
        self.epoch = epoch

    def _intrinsics(self, seq: str, size: tuple[int, int]) -> np.ndarray:
        """``cam.txt`` of ``seq``, checked against the frames' ``size`` (W, H) once."""
        if seq not in self._K:
            path = self.dump.cam(seq)
            K = np.loadtxt(path, ndmin=2)
            if K.shape != (3, 3):
                raise ValueError(f"{path}: expected a 3x3 matrix, got shape {K.shape}")
            if not np.isfinite(K).all():
                raise ValueError(f"{path}: non-finite value in K")
            # Row 1 holds fx and cx, row 2 fy and cy: name the row that is wrong.
            row1_ok = K[0, 0] > 0 and -0.5 <= K[0, 2] <= size[0] - 0.5
            check_camera_matrix(K, path, 1 if not row1_ok else 2, "K", size)
            self._K[seq] = K
        return self._K[seq]

    def _pose_table(self, seq: str) -> dict[str, np.ndarray] | None:
        if seq not in self._poses:
            self._poses[seq] = self.dump.poses(seq)
        return self._poses[seq]

    def _load(self, index: int) -> dict:
        seq, frames = self.snippets[index]
        imgs = [cv2.cvtColor(read_bgr(self.dump.image(seq, f)), cv2.COLOR_BGR2RGB) for f in frames]
        # One (3, H, W, 3) array, permuted: the layout (strides) the colour jitter has always seen.
        images = torch.from_numpy(np.stack(imgs)).permute(0, 3, 1, 2).float().div_(255.0)
        path = self.dump.matches(seq, frames[1])
        with np.load(path) as z:
            matches = torch.from_numpy(z["matches"].astype(np.float32))
            valid = torch.from_numpy(z["valid"].astype(bool))
        # A NaN/inf coordinate is data, not a crash: the row becomes invalid (zero) before any
        # loss samples an image at it, and is counted.
        finite = torch.isfinite(matches).all(-1)
        nonfinite = int((valid & ~finite).sum())
        if nonfinite:
            valid = valid & finite
            if path not in self._warned:
                self._warned.add(path)
                warnings.warn(f"{path}: {nonfinite} matches with non-finite coordinates "
                              "(made invalid)", stacklevel=2)
        matches = torch.where(finite[..., None], matches, torch.zeros_like(matches))
        item = {
            "images": images,
            "K": torch.from_numpy(self._intrinsics(seq, (images.shape[-1], images.shape[-2]))
                                  .astype(np.float32)),
            "matches": matches,
            "valid": valid,
            "nonfinite_matches": nonfinite,
            "seq": seq,
            "frame": frames[1],
            "flipped": False,
        }
        poses = self._pose_table(seq)
        if poses is not None and all(f in poses for f in frames):
            T = np.stack([poses[f] for f in frames]).astype(np.float32)
            item["poses"] = torch.from_numpy(T)
        gt = self.dump.gt(seq, frames[1])
        if gt.is_file():
            with np.load(gt) as g:
                item["depth_gt"] = torch.from_numpy(g["depth"].astype(np.float32))[None]
                if "moving" in g:
                    item["moving_gt"] = torch.from_numpy(g["moving"].astype(bool))[None]
        return item

    def _color(self, images: torch.Tensor, g: torch.Generator) -> torch.Tensor:
        import torchvision.transforms.functional as TF

        b, c, s, h = self.jitter
        u = torch.rand(4, generator=g)
        factors = [1 + b * (2 * u[0] - 1), 1 + c * (2 * u[1] - 1), 1 + s * (2 * u[2] - 1),
                   h * (2 * u[3] - 1)]
        ops = [TF.adjust_brightness, TF.adjust_contrast, TF.adjust_saturation, TF.adjust_hue]
        # One draw for the three frames: (3, 3, H, W) goes through each op as a batch, so every
        # frame gets the same factors (contrast uses each frame's own mean grey, as torchvision).
        for k in torch.randperm(4, generator=g).tolist():
            images = ops[k](images, float(factors[k]))
        return images.clamp_(0.0, 1.0)

    def __getitem__(self, index: int) -> dict:
        item = self._load(index)
        if self.augment:
            g = torch.Generator().manual_seed(self.seed * 1_000_003 + self.epoch * 7_919 + index)
            if self.color and float(torch.rand(1, generator=g)) < self.p_color:
                item["images"] = self._color(item["images"], g)
            if self.flip and float(torch.rand(1, generator=g)) < self.p_flip:
                item = flip_snippet(item, self.flip_about)
        # The decoded frames are a permuted (channels-last) view, and the jitter's output keeps
        # or drops that layout: a contiguous batch makes the networks' CPU step 13-19 % faster
        # than the permuted one (benchmarks/bench_cpu_step.py), whatever the weights' layout.
        item["images"] = item["images"].contiguous()
        return item
