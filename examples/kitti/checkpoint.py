"""Training checkpoints of the KITTI example: one safe reader, one atomic writer.

A ``checkpoint.pt`` is read with ``torch.load(weights_only=True)``: it may hold tensors and plain
Python data (dicts, lists, tuples, numbers, strings) only, so a hostile file cannot run code when
``train --resume``, ``evaluate_depth`` or ``evaluate_pose`` opens it. For that, the RNG states the
trainer stores are tensors and plain numbers (:func:`rng_state`): NumPy's state as its key
tensor and integers, Python's ``random.getstate()`` as a list of integers. Checkpoints written
before this format hold NumPy's state as an array; NumPy's array reconstruction (and nothing
else) is allowed as well, so they still load.

A file that does not load (garbage, empty, truncated, a refused object, not a training
checkpoint) raises :class:`CheckpointError`, a one-line message naming the file.

Writes are atomic (:func:`save`: a temporary ``<path>.tmp.<pid>``, then ``os.replace``), so a
crash mid-write leaves the previous checkpoint intact; the temporary file is removed when the
write fails, and :func:`remove_stale_tmp` removes those a killed process left behind.
"""

from __future__ import annotations

import glob
import os
import pickle
import random
import re
from typing import Any

import numpy as np
import torch

from examples.kitti.errors import UserError
from examples.kitti.models import SfMModel, model_from_settings

__all__ = [
    "CheckpointError",
    "load",
    "load_checkpoint",
    "model_from_checkpoint",
    "save",
    "remove_stale_tmp",
    "rng_state",
    "set_rng_state",
]

_REQUIRED = ("model", "args", "num_scales", "image_size")


class CheckpointError(UserError):
    """A checkpoint that cannot be loaded (or does not fit); the message names the file."""


def _numpy_array_globals() -> list[Any]:
    """The globals that unpickle a plain NumPy array (older checkpoints' RNG state), only."""
    core = getattr(np, "_core", None) or np.core  # NumPy 2 renamed np.core to np._core
    return [core.multiarray._reconstruct, np.ndarray, np.dtype, type(np.dtype(np.uint32))]


def _why(e: BaseException) -> str:
    msg = str(e)
    m = re.search(r"Unsupported global: GLOBAL ([\w.]+)", msg)
    if m:
        # torch's own message goes on to explain how to load the file anyway; the point here is
        # that it is not loaded.
        return f"refused: it holds a Python object ({m.group(1)}), not only tensors and data"
    if isinstance(e, EOFError) or not msg.strip():
        return "empty or truncated file"
    first = msg.strip().splitlines()[0]
    return first if len(first) <= 200 else first[:200] + "..."


def load(path: str | os.PathLike, device: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a training checkpoint safely (``weights_only=True``); raises :class:`CheckpointError`.

    Example:
        >>> import tempfile, pathlib
        >>> bad = pathlib.Path(tempfile.mkdtemp()) / "checkpoint.pt"
        >>> _ = bad.write_bytes(b"not a checkpoint")
        >>> try:
        ...     load(bad)
        ... except CheckpointError as e:
        ...     print(str(e).startswith(f"{bad}: not a loadable checkpoint"))
        True
    """
    if not os.path.isfile(path):
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        with torch.serialization.safe_globals(_numpy_array_globals()):
            ckpt = torch.load(path, map_location=device, weights_only=True)
    except (pickle.UnpicklingError, EOFError, RuntimeError, ValueError, OSError, KeyError,
            TypeError, AttributeError, IndexError) as e:
        raise CheckpointError(f"{path}: not a loadable checkpoint ({_why(e)})") from e
    if not isinstance(ckpt, dict) or any(k not in ckpt for k in _REQUIRED):
        missing = [k for k in _REQUIRED if not isinstance(ckpt, dict) or k not in ckpt]
        raise CheckpointError(
            f"{path}: not a checkpoint of examples.kitti.train (no {', '.join(missing)})"
        )
    return ckpt


def model_from_checkpoint(ckpt: dict[str, Any], path: str | os.PathLike = "checkpoint") -> SfMModel:
    """The model a checkpoint describes (its ``args``), with the checkpoint's weights: the
    averaged ones (``--ema``) where the checkpoint holds them."""
    try:
        model = model_from_settings(ckpt["args"], ckpt["num_scales"])
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: settings do not describe a model ({e!r})") from e
    load_weights(model, ckpt["ema"] if "ema" in ckpt else ckpt["model"], path)
    return model


def load_weights(model: torch.nn.Module, state: dict[str, Any], path: str | os.PathLike) -> None:
    """``model.load_state_dict(state)``, a mismatch being a one-line :class:`CheckpointError`."""
    try:
        model.load_state_dict(state)
    except (RuntimeError, TypeError, AttributeError) as e:
        # torch lists every mismatching key over many lines; the first line says what it is.
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CheckpointError(f"{path}: weights do not fit the model ({first})") from e


def load_checkpoint(
    path: str | os.PathLike, device: str | torch.device = "cpu"
) -> tuple[SfMModel, dict[str, Any]]:
    """Rebuild the model of a training checkpoint; returns ``(model in eval mode, checkpoint)``."""
    ckpt = load(path, device)
    model = model_from_checkpoint(ckpt, path)
    return model.to(device).eval(), ckpt


def save(obj: dict[str, Any], path: str | os.PathLike) -> None:
    """Write ``obj`` to ``path`` atomically; on any failure the temporary file is removed."""
    # A crash while writing leaves the previous checkpoint intact: write aside, then rename
    # (os.replace is atomic on POSIX when both paths are on one file system).
    tmp = f"{path}.tmp.{os.getpid()}"
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def remove_stale_tmp(path: str | os.PathLike) -> list[str]:
    """Remove the ``<path>.tmp.<pid>`` files of processes that no longer run; returns them.

    A file of a live process other than this one is left alone: it may be writing right now.
    """
    removed = []
    for tmp in glob.glob(f"{glob.escape(str(path))}.tmp.*"):
        pid = tmp.rsplit(".", 1)[-1]
        if pid.isdigit() and int(pid) != os.getpid() and _alive(int(pid)):
            continue
        try:
            os.remove(tmp)
        except FileNotFoundError:
            continue
        removed.append(tmp)
    return removed


def rng_state() -> dict[str, Any]:
    """The global RNG states (torch, NumPy's legacy global, Python's, CUDA's) as tensors and
    plain numbers, so that a checkpoint holding them loads with ``weights_only=True``."""
    name, keys, pos, has_gauss, cached = np.random.get_state()  # noqa: NPY002 (what data code uses)
    version, internal, gauss = random.getstate()
    state: dict[str, Any] = {
        "torch": torch.get_rng_state(),
        "numpy": {
            "name": str(name),
            "keys": torch.from_numpy(np.asarray(keys, dtype=np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached_gaussian": float(cached),
        },
        "python": {"version": int(version), "state": [int(v) for v in internal], "gauss": gauss},
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore :func:`rng_state`'s states (also the tuples older checkpoints stored)."""
    torch.set_rng_state(state["torch"])
    npy = state["numpy"]
    if isinstance(npy, dict):
        keys = npy["keys"].cpu().numpy().astype(np.uint32)
        npy = (npy["name"], keys, npy["pos"], npy["has_gauss"], npy["cached_gaussian"])
    np.random.set_state(npy)  # noqa: NPY002
    py = state["python"]
    if isinstance(py, dict):
        py = (py["version"], tuple(py["state"]), py["gauss"])
    random.setstate(py)
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
