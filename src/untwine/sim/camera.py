"""Top-down depth camera: MuJoCo depth and segmentation renders -> DepthFrame + part-id mask.

MuJoCo cameras look along their local -z with y up; :class:`DepthFrame` uses
OpenCV's convention (x right, y down, z forward). The camera-to-world pose is
therefore MuJoCo's camera rotation times diag(1, -1, -1).
"""

from __future__ import annotations

import mujoco
import numpy as np

from untwine.sim.world import GRIPPER_GROUP, CameraSpec
from untwine.vision.depth import CameraIntrinsics, DepthFrame

_MJ_TO_CV = np.diag([1.0, -1.0, -1.0])


def camera_pose(model: mujoco.MjModel, data: mujoco.MjData, cam_id: int) -> np.ndarray:
    """4x4 camera-to-world pose in OpenCV convention."""
    pose = np.eye(4)
    pose[:3, :3] = data.cam_xmat[cam_id].reshape(3, 3) @ _MJ_TO_CV
    pose[:3, 3] = data.cam_xpos[cam_id]
    return pose


def intrinsics(model: mujoco.MjModel, cam_id: int, width: int, height: int) -> CameraIntrinsics:
    return CameraIntrinsics.from_fov(np.deg2rad(float(model.cam_fovy[cam_id])), width, height)


class DepthCamera:
    """Renders depth and part ids with one offscreen MuJoCo renderer (EGL/OSMesa, no display)."""

    def __init__(
        self,
        model: mujoco.MjModel,
        spec: CameraSpec,
        geom_part: np.ndarray,
        flex_part: np.ndarray | None = None,
    ) -> None:
        self.model = model
        self.spec = spec
        self.renderer = mujoco.Renderer(model, spec.height, spec.width)
        self.option = mujoco.MjvOption()
        self.option.geomgroup[GRIPPER_GROUP] = 0
        self.option.sitegroup[:] = 0
        # geom id -> part id lookup, one extra slot for "no geom"
        self._lut = np.concatenate([geom_part.astype(np.int32), np.array([-1], np.int32)])
        # flex id -> part id (harness cables)
        self._flex_lut = np.zeros(0, np.int32) if flex_part is None else flex_part.astype(np.int32)

    def close(self) -> None:
        self.renderer.close()

    def render(
        self,
        data: mujoco.MjData,
        cam_id: int,
        rng: np.random.Generator | None = None,
        noise: bool | None = None,
        with_mask: bool = True,
    ) -> tuple[DepthFrame, np.ndarray | None]:
        r = self.renderer
        r.update_scene(data, camera=cam_id, scene_option=self.option)
        try:
            depth, mask = self._one_pass(with_mask)
        except AttributeError:  # a MuJoCo whose Renderer hides its context: two passes
            depth, mask = self._two_passes(with_mask)
        far = float(self.model.vis.map.zfar * self.model.stat.extent)
        depth[depth >= 0.999 * far] = np.nan
        if noise if noise is not None else self.spec.noise:
            depth = add_structured_light_noise(depth, self.spec, rng or np.random.default_rng())
            if mask is not None:
                mask = np.where(np.isfinite(depth), mask, -1)
        frame = DepthFrame(
            data=depth,
            intrinsics=intrinsics(self.model, cam_id, self.spec.width, self.spec.height),
            pose=camera_pose(self.model, data, cam_id),
            meta={"camera": str(mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_CAMERA, cam_id))},
        )
        return frame, mask

    def _one_pass(self, with_mask: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Depth and (optionally) part ids from a single segmentation-coloured render.

        MuJoCo's ``Renderer`` draws the same flat-coloured (segmentation) scene for depth
        and for segmentation, and renders it once per request; reading the colour and the
        depth buffer of one pass gives both for the price of one.
        """
        r = self.renderer
        scene, ctx, rect = r._scene, r._mjr_context, r._rect  # noqa: SLF001
        if r._gl_context:  # noqa: SLF001 - another renderer (a colour picture) may be current
            r._gl_context.make_current()  # noqa: SLF001
        flags = scene.flags.copy()
        try:
            scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
            scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
            mujoco.mjr_render(rect, scene, ctx)
            h, w = self.spec.height, self.spec.width
            zbuf = np.empty((h, w), np.float32)
            rgb = np.empty((h, w, 3), np.uint8) if with_mask else None
            mujoco.mjr_readPixels(rgb, zbuf, rect, ctx)
        finally:
            np.copyto(scene.flags, flags)
        extent = float(self.model.stat.extent)
        near = np.float32(self.model.vis.map.znear * extent)
        far = np.float32(self.model.vis.map.zfar * extent)
        # reversed-Z perspective depth buffer to metres (as mujoco.Renderer does)
        c = np.float32(-0.5) * (-(far + near) / (far - near)) - np.float32(0.5)
        dd = np.float32(-0.5) * (-(np.float32(2) * far * near) / (far - near))
        with np.errstate(divide="ignore", invalid="ignore"):  # empty pixels: far, then NaN
            depth = (dd / (zbuf.astype(np.float64) + c)).astype(np.float32)[::-1].copy()
        mask = None
        if rgb is not None:
            seg = (
                rgb[..., 0].astype(np.int32)
                | (rgb[..., 1].astype(np.int32) << 8)
                | (rgb[..., 2].astype(np.int32) << 16)
            )
            # segmentation colour k + 1 is scene geom k; 0 is the background
            lut = np.full(scene.ngeom + 1, -1, np.int32)
            geom_type = int(mujoco.mjtObj.mjOBJ_GEOM)
            flex_type = int(mujoco.mjtObj.mjOBJ_FLEX)
            nflex = len(self._flex_lut)
            for k in range(scene.ngeom):
                g = scene.geoms[k]
                if g.segid >= 0 and g.objtype == geom_type and 0 <= g.objid < len(self._lut) - 1:
                    lut[g.segid + 1] = self._lut[g.objid]
                elif g.segid >= 0 and g.objtype == flex_type and 0 <= g.objid < nflex:
                    lut[g.segid + 1] = self._flex_lut[g.objid]
            mask = lut[np.clip(seg, 0, scene.ngeom)][::-1].copy()
        return depth, mask

    def _two_passes(self, with_mask: bool) -> tuple[np.ndarray, np.ndarray | None]:
        r = self.renderer
        r.enable_depth_rendering()
        depth = r.render().astype(np.float32).copy()
        r.disable_depth_rendering()
        mask = None
        if with_mask:
            r.enable_segmentation_rendering()
            seg = r.render()
            r.disable_segmentation_rendering()
            ids, types = seg[..., 0], seg[..., 1]
            geom_ids = np.where(types == int(mujoco.mjtObj.mjOBJ_GEOM), ids, -1)
            mask = self._lut[np.where(geom_ids >= 0, geom_ids, len(self._lut) - 1)]
        return depth, mask


def add_structured_light_noise(
    depth: np.ndarray, spec: CameraSpec, rng: np.random.Generator
) -> np.ndarray:
    """Gaussian depth noise plus dropouts at depth edges, like a structured-light scanner."""
    d = depth.astype(np.float32).copy()
    filled = np.where(np.isfinite(d), d, np.nanmax(d) if np.isfinite(d).any() else 0.0)
    jump = np.zeros(d.shape, dtype=np.float32)
    jump[:, 1:] = np.maximum(jump[:, 1:], np.abs(np.diff(filled, axis=1)))
    jump[:, :-1] = np.maximum(jump[:, :-1], np.abs(np.diff(filled, axis=1)))
    jump[1:, :] = np.maximum(jump[1:, :], np.abs(np.diff(filled, axis=0)))
    jump[:-1, :] = np.maximum(jump[:-1, :], np.abs(np.diff(filled, axis=0)))
    edge = jump > spec.edge_jump
    drop = (edge & (rng.random(d.shape) < spec.edge_dropout)) | (
        rng.random(d.shape) < spec.random_dropout
    )
    d = d + rng.normal(0.0, spec.noise_sigma, d.shape).astype(np.float32)
    d[drop] = np.nan
    return d
