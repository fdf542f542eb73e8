"""Depth frames, camera intrinsics and height maps (metres, float32, NaN = missing).

Two projections are supported by one type, :class:`DepthFrame`:

* **pinhole** (``intrinsics`` set): ``data`` is depth along the optical axis in
  metres, as a real depth camera reports it;
* **orthographic** (``pixel_size`` set): ``data`` is the height above the bin
  floor in metres, one pixel covering ``pixel_size`` x ``pixel_size`` metres
  (the format of the thesis author's 8-bit height maps).

Perception works on the orthographic form: :meth:`DepthFrame.height_map`
converts a top-down pinhole frame into it. Both forms keep their geometry right
through :meth:`DepthFrame.resize` and :meth:`DepthFrame.crop`, the usual source
of wrong intrinsics in user code.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import cv2
import numpy as np

from untwine.errors import UntwineError

MAX_SIDE = 8192
"""Images larger than this many pixels on a side are refused."""


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels for an image of ``width`` x ``height``.

    The pixel centre convention is OpenCV's: pixel (u, v) covers [u, u+1) and
    its centre is at u + 0.5 in continuous coordinates, so ``cx`` for a
    centred principal point is ``width / 2``.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("fx", "fy"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or v <= 0:
                raise UntwineError(f"camera intrinsics: {name} must be a positive number, got {v}")
        for name in ("cx", "cy"):
            if not np.isfinite(float(getattr(self, name))):
                raise UntwineError(f"camera intrinsics: {name} must be finite")
        _check_size(self.width, self.height, "camera intrinsics")

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K."""
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )

    @classmethod
    def from_matrix(cls, K: np.ndarray, width: int, height: int) -> CameraIntrinsics:
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise UntwineError(f"camera matrix K must be a finite 3x3 array, got shape {K.shape}")
        return cls(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), width, height)

    @classmethod
    def from_fov(cls, fovy_rad: float, width: int, height: int) -> CameraIntrinsics:
        """Square-pixel intrinsics from a vertical field of view (MuJoCo's convention)."""
        f = 0.5 * height / np.tan(0.5 * fovy_rad)
        return cls(f, f, width / 2.0, height / 2.0, width, height)

    def resized(self, width: int, height: int) -> CameraIntrinsics:
        sx, sy = width / self.width, height / self.height
        return CameraIntrinsics(
            self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, int(width), int(height)
        )

    def cropped(self, x0: int, y0: int, width: int, height: int) -> CameraIntrinsics:
        return CameraIntrinsics(
            self.fx, self.fy, self.cx - x0, self.cy - y0, int(width), int(height)
        )


def _check_size(width: int, height: int, what: str) -> None:
    if int(width) < 1 or int(height) < 1:
        raise UntwineError(f"{what}: image size must be at least 1x1, got {width}x{height}")
    if int(width) > MAX_SIDE or int(height) > MAX_SIDE:
        raise UntwineError(
            f"{what}: image of {width}x{height} px exceeds the {MAX_SIDE} px limit per side"
        )


@dataclass(frozen=True)
class DepthFrame:
    """A depth image or a height map in metres (float32, NaN for missing pixels).

    Exactly one of ``intrinsics`` (pinhole depth image) or ``pixel_size``
    (orthographic height map, metres per pixel) is set. ``pose`` is the 4x4
    camera-to-world transform of a pinhole camera; for a height map,
    ``origin`` is the world (x, y) of the centre of pixel (0, 0), with u along
    +x and v along -y (image rows go towards -y, as seen from above).
    """

    data: np.ndarray
    intrinsics: CameraIntrinsics | None = None
    pixel_size: float | None = None
    pose: np.ndarray | None = None
    origin: tuple[float, float] = (0.0, 0.0)
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        data = np.asarray(self.data)
        if data.ndim != 2:
            raise UntwineError(f"depth data must be a 2-D array, got shape {data.shape}")
        if not (np.issubdtype(data.dtype, np.floating) or np.issubdtype(data.dtype, np.integer)):
            raise UntwineError(f"depth data must be numeric, got dtype {data.dtype}")
        _check_size(data.shape[1], data.shape[0], "depth frame")
        data = data.astype(np.float32, copy=False)
        data = np.where(np.isfinite(data), data, np.float32(np.nan)).astype(np.float32)
        object.__setattr__(self, "data", data)
        if (self.intrinsics is None) == (self.pixel_size is None):
            raise UntwineError("a depth frame needs exactly one of: intrinsics, pixel_size")
        if self.pixel_size is not None:
            ps = float(self.pixel_size)
            if not np.isfinite(ps) or ps <= 0:
                raise UntwineError(f"pixel size must be a positive number of metres, got {ps}")
            if ps > 1.0:
                raise UntwineError(f"pixel size of {ps} m per pixel is absurd (more than 1 m)")
            object.__setattr__(self, "pixel_size", ps)
        if self.intrinsics is not None and (
            self.intrinsics.width != data.shape[1] or self.intrinsics.height != data.shape[0]
        ):
            raise UntwineError(
                f"intrinsics are for {self.intrinsics.width}x{self.intrinsics.height} px but the "
                f"image is {data.shape[1]}x{data.shape[0]} px (resize the frame, not the array)"
            )
        if self.pose is not None:
            pose = np.asarray(self.pose, dtype=np.float64)
            if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
                raise UntwineError("camera pose must be a finite 4x4 matrix")
            object.__setattr__(self, "pose", pose)

    # ------------------------------------------------------------------ basics
    @property
    def height(self) -> int:
        return int(self.data.shape[0])

    @property
    def width(self) -> int:
        return int(self.data.shape[1])

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    @property
    def is_height_map(self) -> bool:
        return self.pixel_size is not None

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.data)

    def replace(self, **changes: object) -> DepthFrame:
        return dataclasses.replace(self, **changes)

    # --------------------------------------------------------------- geometry
    def resize(self, width: int, height: int) -> DepthFrame:
        """Resize (nearest for validity, area/linear for values) keeping geometry right."""
        _check_size(width, height, "resize")
        return self.regridded(_resize_nan(self.data, int(width), int(height)))

    def regridded(self, data: np.ndarray) -> DepthFrame:
        """``data``, resampled by the caller from this frame onto a grid of another size over
        the same extent, with this frame's geometry rescaled to it (as ``resize`` does)."""
        height, width = data.shape
        if self.intrinsics is not None:
            return self.replace(data=data, intrinsics=self.intrinsics.resized(width, height))
        assert self.pixel_size is not None
        sx, sy = self.width / width, self.height / height
        if abs(self.width / sy - width) > 1.0 or abs(self.height / sx - height) > 1.0:
            raise UntwineError(
                "a height map has square pixels: resize it with the same factor on both axes"
            )
        ps = self.pixel_size * 0.5 * (sx + sy)
        # keep the world position of the image's top-left corner fixed
        x0 = self.origin[0] - 0.5 * self.pixel_size + 0.5 * ps
        y0 = self.origin[1] + 0.5 * self.pixel_size - 0.5 * ps
        return self.replace(data=data, pixel_size=ps, origin=(x0, y0))

    def crop(self, x0: int, y0: int, width: int, height: int) -> DepthFrame:
        """Crop the pixel window [x0, x0+width) x [y0, y0+height)."""
        x0, y0, width, height = int(x0), int(y0), int(width), int(height)
        if x0 < 0 or y0 < 0 or width < 1 or height < 1:
            raise UntwineError(f"crop window ({x0}, {y0}, {width}, {height}) is invalid")
        if x0 + width > self.width or y0 + height > self.height:
            raise UntwineError(
                f"crop window ({x0}, {y0}, {width}, {height}) leaves the "
                f"{self.width}x{self.height} image"
            )
        data = self.data[y0 : y0 + height, x0 : x0 + width].copy()
        if self.intrinsics is not None:
            return self.replace(
                data=data, intrinsics=self.intrinsics.cropped(x0, y0, width, height)
            )
        assert self.pixel_size is not None
        origin = (self.origin[0] + x0 * self.pixel_size, self.origin[1] - y0 * self.pixel_size)
        return self.replace(data=data, origin=origin)

    def deproject(
        self, u: np.ndarray, v: np.ndarray, value: np.ndarray | None = None
    ) -> np.ndarray:
        """Pixel centres (u, v) -> 3-D points (..., 3) in metres.

        Pinhole frames give camera coordinates (x right, y down, z forward);
        height maps give world coordinates (x, y, height above the floor).
        ``value`` overrides the depth/height read from the image.
        """
        u = np.asarray(u, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        if value is None:
            ui = np.clip(np.rint(u).astype(int), 0, self.width - 1)
            vi = np.clip(np.rint(v).astype(int), 0, self.height - 1)
            value = self.data[vi, ui]
        value = np.asarray(value, dtype=np.float64)
        if self.intrinsics is not None:
            k = self.intrinsics
            x = (u + 0.5 - k.cx) / k.fx * value
            y = (v + 0.5 - k.cy) / k.fy * value
            return np.stack([x, y, value], axis=-1)
        assert self.pixel_size is not None
        x = self.origin[0] + u * self.pixel_size
        y = self.origin[1] - v * self.pixel_size
        return np.stack([x, y, value], axis=-1)

    def to_world(self, u: np.ndarray, v: np.ndarray, value: np.ndarray | None = None) -> np.ndarray:
        """Pixel centres -> world points; pinhole frames need a ``pose``."""
        p = self.deproject(u, v, value)
        if self.intrinsics is None:
            return p
        if self.pose is None:
            raise UntwineError("this depth frame has no camera pose: world coordinates unknown")
        return p @ self.pose[:3, :3].T + self.pose[:3, 3]

    def height_map(self, floor_depth: float | None = None) -> DepthFrame:
        """The orthographic height map above the floor that perception works on.

        A height map is returned as it is. A pinhole frame must look straight
        down (camera z within 2 degrees of world -z when a pose is known): its
        heights are ``floor_depth - depth`` on the same pixel grid, and its
        pixel size is the footprint of one pixel on the floor. The mapping
        back to the world stays exact through the original frame, kept in
        ``meta['source']``. ``floor_depth`` defaults to the 99th percentile of
        the valid depths (the bin floor is the farthest large surface).
        """
        if self.is_height_map:
            return self
        assert self.intrinsics is not None
        if self.pose is not None:
            z = self.pose[:3, 2]
            if z[2] > -np.cos(np.deg2rad(2.0)):
                raise UntwineError("height maps need a camera looking straight down")
        valid = self.valid
        if not valid.any():
            raise UntwineError("depth frame has no valid pixels")
        if floor_depth is None:
            floor_depth = float(np.percentile(self.data[valid], 99))
        if not np.isfinite(floor_depth) or floor_depth <= 0:
            raise UntwineError(
                f"floor depth must be a positive number of metres, got {floor_depth}"
            )
        h = np.float32(floor_depth) - self.data
        h = np.where(valid, np.maximum(h, 0.0), np.nan).astype(np.float32)
        ps = floor_depth / np.sqrt(self.intrinsics.fx * self.intrinsics.fy)
        meta = dict(self.meta)
        meta["source"] = self
        meta["floor_depth"] = float(floor_depth)
        return DepthFrame(data=h, pixel_size=float(ps), meta=meta)

    @property
    def knows_world(self) -> bool:
        """Whether pixels map to world coordinates (height maps, posed cameras)."""
        src = self.meta.get("source")
        if isinstance(src, DepthFrame):
            return src.pose is not None
        return self.intrinsics is None or self.pose is not None

    def grasp_to_world(self, u: float, v: float, height: float) -> np.ndarray:
        """World position of a grasp found on this height map at pixel (u, v)."""
        src = self.meta.get("source")
        if isinstance(src, DepthFrame) and src.intrinsics is not None:
            depth = self.meta["floor_depth"] - height
            return src.to_world(np.array(u), np.array(v), np.array(depth))
        return self.to_world(np.array(u), np.array(v), np.array(height))


def _resize_nan(data: np.ndarray, width: int, height: int) -> np.ndarray:
    """Resize with NaN-aware averaging: a pixel is missing only if all its sources are."""
    valid = np.isfinite(data)
    filled = np.where(valid, data, 0.0).astype(np.float32)
    shrink = width < data.shape[1] or height < data.shape[0]
    interp = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
    num = cv2.resize(filled, (width, height), interpolation=interp)
    den = cv2.resize(valid.astype(np.float32), (width, height), interpolation=interp)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = num / den
    out[den < 0.5] = np.nan
    return out.astype(np.float32)
