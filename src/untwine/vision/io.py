"""Depth loaders: every unit conversion happens here, at the edge.

=====================  ==================================================
file                   becomes
=====================  ==================================================
``.npz``               ``depth`` (metres) and ``K`` (3x3) -> pinhole frame;
                       ``height`` (metres) and ``pixel_size`` -> height map
``.npy``               metres: a height map with ``pixel_size``, or a depth
                       image with ``intrinsics``
16-bit PNG             depth in millimetres (0 = missing) with
                       ``intrinsics``, or with ``pixel_size`` as an
                       orthographic depth image turned into heights
8-bit PNG (grey/RGB)   height map, brighter = higher: 0..255 spans
                       ``height_range`` metres, ``pixel_size`` metres/px
=====================  ==================================================
"""

from __future__ import annotations

import warnings
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from untwine.errors import UntwineError
from untwine.vision.depth import MAX_SIDE, CameraIntrinsics, DepthFrame

Image.MAX_IMAGE_PIXELS = MAX_SIDE * MAX_SIDE


def _check_scale(name: str, value: float | None) -> None:
    if value is None:
        return
    if not np.isfinite(value) or value <= 0:
        raise UntwineError(f"{name} must be a positive number of metres, got {value}")
    if value > 100:
        raise UntwineError(f"{name} of {value} m is absurd")


def load_depth(
    path: str | Path,
    *,
    pixel_size: float | None = None,
    height_range: float | None = None,
    intrinsics: CameraIntrinsics | None = None,
) -> DepthFrame:
    """Load a depth image or height map as a :class:`DepthFrame` in metres."""
    path = Path(path)
    _check_scale("pixel size", pixel_size)
    _check_scale("height range", height_range)
    _check_file(path)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        frame = _load_npz(path, pixel_size, intrinsics)
    elif suffix == ".npy":
        frame = _from_metres(_load_npy(path), path, pixel_size, intrinsics)
    else:
        frame = _load_image(path, pixel_size, height_range, intrinsics)
    valid = frame.data[frame.valid]
    if valid.size == 0:
        raise UntwineError(f"{path}: no valid depth pixels (all missing)")
    if float(valid.max() - valid.min()) <= 0:
        raise UntwineError(f"{path}: constant image: no depth variation to find grasps in")
    return frame


def _load_npy(path: Path) -> np.ndarray:
    try:
        return np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise UntwineError(f"{path}: not a readable .npy array ({exc})") from None


def _load_npz(
    path: Path, pixel_size: float | None, intrinsics: CameraIntrinsics | None
) -> DepthFrame:
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise UntwineError(f"{path}: not a readable .npz archive ({exc})") from None
    if "depth" in arrays:
        depth = _numeric(arrays["depth"], path)
        if "K" in arrays and intrinsics is None:
            intrinsics = CameraIntrinsics.from_matrix(arrays["K"], depth.shape[-1], depth.shape[0])
        return _from_metres(depth, path, pixel_size, intrinsics, kind="depth")
    if "height" in arrays:
        ps = pixel_size
        if ps is None and "pixel_size" in arrays:
            ps = _scalar(arrays["pixel_size"], path, "pixel_size")
            _check_scale(f"{path}: pixel_size", ps)
        return _from_metres(_numeric(arrays["height"], path), path, ps, None, kind="height")
    raise UntwineError(
        f"{path}: .npz needs a 'depth' (with 'K') or a 'height' array, "
        f"found {sorted(arrays) or 'nothing'}"
    )


def _scalar(a: np.ndarray, path: Path, key: str) -> float:
    a = np.asarray(a)
    if a.size != 1 or a.dtype.kind not in "fiu":
        raise UntwineError(
            f"{path}: '{key}' must be one number (metres), got {a.dtype} of shape {a.shape}"
        )
    return float(a.reshape(-1)[0])


def _numeric(a: np.ndarray, path: Path) -> np.ndarray:
    a = np.asarray(a)
    if a.dtype.kind not in "fiu":
        raise UntwineError(f"{path}: depth must be numeric, got dtype {a.dtype}")
    if a.ndim == 3 and a.shape[-1] == 1:
        a = a[..., 0]
    if a.ndim != 2:
        raise UntwineError(f"{path}: depth must be a 2-D array, got shape {a.shape}")
    if a.size == 0:
        raise UntwineError(f"{path}: depth array is empty")
    with np.errstate(over="ignore", invalid="ignore"):  # beyond float32: inf, then invalid
        return a.astype(np.float32)


def _from_metres(
    a: np.ndarray,
    path: Path,
    pixel_size: float | None,
    intrinsics: CameraIntrinsics | None,
    kind: str = "metres",
) -> DepthFrame:
    a = _numeric(a, path)
    if intrinsics is not None and kind != "height":
        if intrinsics.width != a.shape[1] or intrinsics.height != a.shape[0]:
            raise UntwineError(
                f"{path}: intrinsics are for {intrinsics.width}x{intrinsics.height}"
                f" px, the image is {a.shape[1]}x{a.shape[0]} px"
            )
        a = np.where(a > 0, a, np.nan)
        _plausible(a, path, "depth")
        return DepthFrame(a, intrinsics=intrinsics)
    if pixel_size is None:
        raise UntwineError(
            f"{path}: needs a pixel size (metres per pixel) for a height map, "
            "or camera intrinsics K for a depth image"
        )
    if kind == "depth":  # orthographic depth: heights above the farthest surface
        a = np.where(a > 0, a, np.nan)
        _plausible(a, path, "depth")
        floor = float(np.nanpercentile(a, 99))
        a = np.maximum(floor - a, 0.0)
    _plausible(a, path, "height")
    return DepthFrame(a, pixel_size=pixel_size)


def _plausible(a: np.ndarray, path: Path, what: str) -> None:
    finite = np.isfinite(a)
    if not finite.any():
        raise UntwineError(f"{path}: no valid {what} pixels")
    vmax = float(np.max(np.abs(a[finite])))
    if vmax > 100:
        raise UntwineError(
            f"{path}: {what} of {vmax:g} is not in metres "
            "(millimetres? divide by 1000 before saving)"
        )


@contextmanager
def open_image(path: str | Path) -> Iterator[Image.Image]:
    """PIL's lazy image, with its size checked against :data:`MAX_SIDE` before any pixel is
    decoded; every failure (PIL's decompression-bomb warning included) is one line."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            im = Image.open(path)
    except (Image.DecompressionBombError, Image.DecompressionBombWarning):
        raise UntwineError(f"{path}: image exceeds the {MAX_SIDE} px limit per side") from None
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as exc:
        raise UntwineError(f"{path}: not a readable image ({exc})") from None
    with im:
        w, h = im.size
        if w > MAX_SIDE or h > MAX_SIDE:
            raise UntwineError(
                f"{path}: image of {w}x{h} px exceeds the {MAX_SIDE} px limit per side"
            )
        yield im


def image_size(path: str | Path) -> tuple[int, int]:
    """(width, height) in pixels of a depth image file, read without loading its pixels
    where the format allows (an ``.npz`` gives its ``depth`` array's)."""
    path = Path(path)
    _check_file(path)
    suffix = path.suffix.lower()
    if suffix not in (".npz", ".npy"):
        with open_image(path) as im:
            return im.size
    try:
        if suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                if "depth" not in z.files:
                    raise UntwineError(f"{path}: --intrinsics needs a 'depth' array in the .npz")
                shape = z["depth"].shape
        else:
            shape = np.load(path, allow_pickle=False, mmap_mode="r").shape
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise UntwineError(f"{path}: not a readable {suffix} array ({exc})") from None
    if len(shape) not in (2, 3) or (len(shape) == 3 and shape[-1] != 1):
        raise UntwineError(f"{path}: depth must be a 2-D array, got shape {shape}")
    return int(shape[1]), int(shape[0])


def _check_file(path: Path) -> None:
    if not path.exists():
        raise UntwineError(f"{path}: no such file")
    if path.is_dir():
        raise UntwineError(f"{path}: is a directory, not an image")
    if not path.is_file():
        raise UntwineError(f"{path}: not a regular file")
    if path.stat().st_size == 0:
        raise UntwineError(f"{path}: file is empty")


def _load_image(
    path: Path,
    pixel_size: float | None,
    height_range: float | None,
    intrinsics: CameraIntrinsics | None,
) -> DepthFrame:
    with open_image(path) as im:
        try:
            im.load()
            mode = im.mode
            arr = np.asarray(im)
        except (OSError, ValueError, SyntaxError) as exc:
            raise UntwineError(f"{path}: not a readable image ({exc})") from None
    if arr.ndim == 3:
        if arr.shape[2] == 4:
            arr = arr[..., :3]
        if arr.shape[2] >= 3 and not (
            np.array_equal(arr[..., 0], arr[..., 1]) and np.array_equal(arr[..., 0], arr[..., 2])
        ):
            raise UntwineError(f"{path}: colour image, not a depth image (channels differ)")
        arr = arr[..., 0]
    if arr.ndim != 2 or arr.size == 0:
        raise UntwineError(f"{path}: not a single-channel depth image")
    h, w = arr.shape
    if h > MAX_SIDE or w > MAX_SIDE:
        raise UntwineError(f"{path}: image of {w}x{h} px exceeds the {MAX_SIDE} px limit per side")
    if arr.dtype == np.uint8:
        if pixel_size is None or height_range is None:
            raise UntwineError(
                f"{path}: an 8-bit height map needs --pixel-size (metres per "
                "pixel) and --height-range (metres for grey levels 0..255)"
            )
        height = arr.astype(np.float32) * np.float32(height_range / 255.0)
        return DepthFrame(height, pixel_size=pixel_size, meta={"source_file": str(path)})
    if arr.dtype in (np.uint16, np.int32, np.uint32) or mode.startswith("I"):
        mm = arr.astype(np.float32)
        return _from_metres(mm / 1000.0, path, pixel_size, intrinsics, kind="depth")
    raise UntwineError(
        f"{path}: unsupported image type {mode} (need 8-bit height map or "
        "16-bit depth in millimetres)"
    )


def save_depth_png(frame: DepthFrame, path: str | Path, height_range: float | None = None) -> None:
    """Write a picture of a frame: an 8-bit height map PNG, brighter = higher."""
    hm = frame.height_map()
    h = np.nan_to_num(hm.data, nan=0.0)
    top = height_range or max(float(h.max()), 1e-6)
    img = np.clip(h / top * 255.0, 0, 255).astype(np.uint8)
    Image.fromarray(img).save(path)
