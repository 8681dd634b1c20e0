"""The simulated forward camera: offscreen MuJoCo rendering with an underwater look.

Intrinsics are those of :func:`iauv_toolbox.geometry.camera.camera_matrix` (MuJoCo's ``fovy``
is the vertical field of view, :func:`~iauv_toolbox.geometry.camera.vertical_fov_deg`);
extrinsics come from ``vehicle.camera`` (:func:`~iauv_toolbox.geometry.camera.camera_to_body_rotation`).
Water is applied per pixel from the depth buffer with the single-scattering model of
:mod:`iauv_toolbox.config.water`:

    I_c = J_c exp(-beta_c r) + B_c (1 - exp(-beta_c r))

in linear radiance (the rendered sRGB-ish values are decoded with gamma 2 first), then
Gaussian sensor noise is added. ``optics.model = "mujoco_fog"`` uses MuJoCo's own linear fog
instead (one colour, no depth pass), ``"clear"`` renders the scene as lit.
"""

from __future__ import annotations

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from iauv_toolbox.config.plant import CameraPlantConfig  # noqa: E402
from iauv_toolbox.config.root import Config  # noqa: E402
from iauv_toolbox.config.vehicle import CameraConfig  # noqa: E402
from iauv_toolbox.config.water import WaterOpticsConfig  # noqa: E402
from iauv_toolbox.geometry.camera import (  # noqa: E402
    camera_matrix,
    camera_to_body_rotation,
    vertical_fov_deg,
)
from iauv_toolbox.interfaces.measurements import CameraFrame  # noqa: E402

from .frames import frd_to_mj, matrix_to_quat, rot_ned_to_mj  # noqa: E402
from .pixel_kernels import SCALEADD_FUSED  # noqa: E402
from .pixel_kernels import load as load_pixel_kernels  # noqa: E402
from .plant import distortion_remap, intrinsics_deviate, real_camera  # noqa: E402
from .view_culling import (  # noqa: E402
    GeomBounds,
    cannot_see,
    opaque_plane,
    rectangle_planes,
    view_planes,
)
from .view_culling import compiled as compiled_culling  # noqa: E402

FloatArray = NDArray[np.float64]

CAMERA_NAME = "front_camera"
VEHICLE_BODY = "vehicle"
#: The panel's textured target plane (``sim.mjcf_world``): opaque, it hides what lies behind.
TARGET_GEOM = "target"
#: Display gamma of rendered values (2 instead of sRGB's ~2.2: encoding is a square root).
_GAMMA = 2.0
#: Rows per strip of the per-pixel passes (cache blocking only: every pass is element-wise, so
#: the image is the same for any strip height; 32 rows of 640 px keep a strip's float buffers
#: in the L2 cache, which made the water model about twice as fast as whole-image passes).
_STRIP_ROWS = 32
#: OpenGL minification filters of ``sim.render.texture_filter`` (GL_LINEAR_MIPMAP_LINEAR,
#: GL_LINEAR_MIPMAP_NEAREST, GL_LINEAR).
_MIN_FILTERS = {"trilinear": 0x2703, "bilinear_mipmap": 0x2701, "bilinear": 0x2601}
#: Geom group that the renderer's scene options never draw: geoms it cannot see
#: (:mod:`sim.view_culling`) are moved there while the scene is built, and back right after.
_CULLED_GROUP = 5


def camera_mount_mj(cam: CameraConfig) -> tuple[FloatArray, FloatArray, float]:
    """Position, quaternion (w, x, y, z) and ``fovy`` [deg] of the MuJoCo camera in the body.

    The MuJoCo camera frame (x right, y up, looking along -z) is the OpenCV optical frame
    (x right, y down, z forward) turned half a turn about x, the same map as FRD -> FLU, so
    its body rotation is the FRD one mapped by :func:`sim.frames.rot_ned_to_mj`.
    """
    R_bc = camera_to_body_rotation(np.radians(cam.mount_rpy_deg))
    pos = frd_to_mj(np.asarray(cam.position_m, dtype=np.float64))
    quat = matrix_to_quat(rot_ned_to_mj(R_bc))
    return pos, quat, vertical_fov_deg(cam.hfov_deg, cam.width_px, cam.height_px)


def camera_xml(cam: CameraConfig, name: str = CAMERA_NAME) -> str:
    """``<camera>`` element for the vehicle body (what ``sim.mjcf_vehicle`` should emit)."""
    pos, quat, fovy = camera_mount_mj(cam)
    p = " ".join(f"{v:.9g}" for v in pos)
    q = " ".join(f"{v:.9g}" for v in quat)
    return f'<camera name="{name}" pos="{p}" quat="{q}" fovy="{fovy:.9g}"/>'


def ray_length_factor(K: FloatArray, width_px: int, height_px: int) -> NDArray[np.float32]:
    """Per-pixel ratio of range along the ray to depth along the optical axis, (H, W) [-]."""
    u = (np.arange(width_px, dtype=np.float64) + 0.5 - K[0, 2]) / K[0, 0]
    v = (np.arange(height_px, dtype=np.float64) + 0.5 - K[1, 2]) / K[1, 1]
    return np.sqrt(1.0 + u[None, :] ** 2 + v[:, None] ** 2).astype(np.float32)


def _decode_lut() -> NDArray[np.float32]:
    return ((np.arange(256, dtype=np.float32) / 255.0) ** _GAMMA).reshape(1, 256)


_DECODE = _decode_lut()


class _WaterTables:
    """Per-optics constants of the water model, folded so that a frame is a few OpenCV passes.

    With ``J`` the decoded radiance, ``t = exp(-beta r)`` and the output gamma-encoded in
    counts, ``255 I^(1/2) = (255^2 B + t (255^2 J - 255^2 B))^(1/2)``: the look-up table
    gives ``255^2 J`` (one table for all channels: a per-channel table is twice as slow in
    OpenCV), ``veil`` is the scalar ``255^2 B_c`` and ``neg_beta`` scales the range.
    """

    def __init__(self, optics: WaterOpticsConfig) -> None:
        s2 = np.float32(255.0**2)
        self.lut = np.ascontiguousarray(_DECODE * s2, dtype=np.float32)
        B = np.asarray(optics.veiling_light_rgb, dtype=np.float64) * float(s2)
        self.veil = (float(B[0]), float(B[1]), float(B[2]), 0.0)
        self.neg_veil = (-float(B[0]), -float(B[1]), -float(B[2]), 0.0)
        self.neg_beta = tuple(-float(b) for b in optics.attenuation_rgb_1_m()) + (0.0,)
        # the same constants as OpenCV uses them on float32 images (scalars cast to float32)
        self.lut_1d = np.ascontiguousarray(self.lut.ravel())
        self.veil32 = np.array(self.veil[:3], dtype=np.float32)
        self.neg_veil32 = np.array(self.neg_veil[:3], dtype=np.float32)


def _transmission(range_m: NDArray[np.float32], w: _WaterTables) -> NDArray:
    """exp(-beta_c r), (H, W, 3) float32, from a contiguous (H, W) float32 range [m]."""
    return cv2.exp(cv2.multiply(cv2.merge([range_m, range_m, range_m]), w.neg_beta))


def _water(
    rgb: NDArray[np.uint8], t: NDArray, w: _WaterTables, out: NDArray | None = None
) -> NDArray:
    """``underwater_image`` from the transmission ``t`` (any row order, contiguous).

    ``out``: a float32 buffer of ``rgb``'s shape to work in (each pass in place) and return;
    None allocates the results.
    """
    # I = J t + B (1 - t) = B + t (J - B), gamma-encoded: 255 sqrt(I)
    if out is None:
        d = cv2.add(cv2.LUT(rgb, w.lut), w.neg_veil)
        return cv2.sqrt(cv2.add(cv2.multiply(d, t), w.veil))
    cv2.LUT(rgb, w.lut, dst=out)
    cv2.add(out, w.neg_veil, dst=out)
    cv2.multiply(out, t, dst=out)
    cv2.add(out, w.veil, dst=out)
    return cv2.sqrt(out, dst=out)


def underwater_image(
    rgb: NDArray[np.uint8], range_m: NDArray[np.float32], optics: WaterOpticsConfig
) -> NDArray[np.float32]:
    """Apply the attenuation / veiling-light model to a rendered image (no noise).

    Parameters
    ----------
    rgb : (H, W, 3) uint8
        Rendered, lit scene (gamma-encoded, gamma 2).
    range_m : (H, W) float32
        Distance from the camera centre to the surface seen by each pixel [m].
    optics : WaterOpticsConfig
        Attenuation coefficients, turbidity and veiling light.

    Returns
    -------
    (H, W, 3) float32
        Gamma-encoded image in [0, 255].
    """
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be (H, W, 3) uint8, is {rgb.shape} {rgb.dtype}")
    if range_m.shape != rgb.shape[:2]:
        raise ValueError(f"range_m must be {rgb.shape[:2]}, is {range_m.shape}")
    r = np.ascontiguousarray(range_m, dtype=np.float32)
    w = _WaterTables(optics)
    out = _water(np.ascontiguousarray(rgb), _transmission(r, w), w)
    return np.asarray(out, dtype=np.float32)


class CameraRenderer:
    """Renders :class:`CameraFrame` objects from the vehicle's ``front_camera``.

    Parameters
    ----------
    model : mujoco.MjModel
        A model built by :func:`sim.mjcf.build_model_xml` (or any model with the camera).
    cfg : Config
        ``vehicle.camera`` (resolution, field of view, mount) and ``sim.optics``.
    rng : numpy.random.Generator, optional
        Source of pixel noise; ``None`` seeds one with 0 (deterministic).
    camera_name : str
        The MuJoCo camera to render.
    plant : CameraPlantConfig, optional
        How the real camera differs from the calibration ``vehicle.camera`` (``sim.plant.camera``):
        the image is rendered from the real mount and, with intrinsic errors, rendered as a
        wider pinhole and resampled (``cv2.remap``) into the real camera's image (focal length,
        principal point, radial distortion). Frames still carry the calibrated K and mount, as
        a detector given an imperfect calibration has them. None = the calibration is exact.
    occluders : tuple of str
        Names of opaque finite plane geoms (missing or non-opaque ones are ignored): geoms
        wholly hidden behind one of them are not drawn (the image is the same).

    Notes
    -----
    Rendering is offscreen (``MUJOCO_GL=egl`` by default) with MuJoCo's OpenGL renderer, the
    one ``mujoco.Renderer`` wraps; colour and depth are read from the same pass (``mujoco.
    Renderer`` reads one of them per pass, which would double the cost of the water model).
    The offscreen buffer's multisampling is set from ``sim.optics.antialias_samples`` when the
    context is made (default 0: 4x MSAA more than doubles the frame time with software OpenGL).
    The water model and the noise work on the buffers as read (rows bottom-up); only the 8-bit
    result is flipped.

    Geoms the camera cannot see are left out of each frame's scene
    (:mod:`sim.view_culling`: wholly outside the view, or wholly behind an opaque
    ``occluders`` plane such as the target); the image is the same byte for byte
    (``tests/sim/test_view_culling.py``). While the scene is built their ``model.geom_group``
    is set to a hidden group and restored right after, so nothing else should read the
    model's geom groups from another thread meanwhile.

    The renderer owns the camera's intrinsics and mount: before every frame it writes ``fovy``
    and, when the camera sits on the ``vehicle`` body, its position and orientation from the
    configuration into the model, so the image matches ``CameraFrame.K`` and
    ``R_body_camera`` exactly unless ``plant`` says the calibration is off. It also sets the model's clipping and fog distances
    (:meth:`set_optics`; MuJoCo scales those by the model extent).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        cfg: Config,
        rng: np.random.Generator | None = None,
        camera_name: str = CAMERA_NAME,
        plant: CameraPlantConfig | None = None,
        occluders: tuple[str, ...] = (TARGET_GEOM,),
    ) -> None:
        cam = cfg.vehicle.camera
        cp = plant if plant is not None else CameraPlantConfig()
        o = cfg.sim.optics
        self._optics = o
        self._model = model
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self.width_px, self.height_px = cam.width_px, cam.height_px
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera_name)
        if cam_id < 0:
            raise ValueError(f"the model has no camera named {camera_name!r}")
        if model.vis.global_.offwidth < cam.width_px or model.vis.global_.offheight < cam.height_px:
            raise ValueError(
                f"the model's offscreen buffer ({model.vis.global_.offwidth} x "
                f"{model.vis.global_.offheight}) is smaller than the camera image "
                f"({cam.width_px} x {cam.height_px}): set <visual><global offwidth offheight>"
            )
        self._cam_id = int(cam_id)
        # the rendered camera is the real one: its mount, and (with intrinsic errors) a wider
        # pinhole resampled into the real image by self._remap
        real = real_camera(cam, cp)
        self._remap: tuple[NDArray[np.float32], NDArray[np.float32]] | None = None
        if intrinsics_deviate(cp):
            hfov_r, map_x, map_y = distortion_remap(cam, cp)
            real = real.model_copy(update={"hfov_deg": hfov_r})
            # the image is worked on as read (rows bottom-up): flip the maps' rows to match
            self._remap = (
                np.ascontiguousarray(map_x[::-1]),
                np.ascontiguousarray(np.float32(cam.height_px - 1) - map_y[::-1]),
            )
        self._mount = camera_mount_mj(real)
        K_render = camera_matrix(real.hfov_deg, cam.width_px, cam.height_px)
        body = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.cam_bodyid[cam_id]))
        self._on_vehicle = body == VEHICLE_BODY
        self._apply_mount()
        self.K = camera_matrix(cam.hfov_deg, cam.width_px, cam.height_px)
        self.R_body_camera = camera_to_body_rotation(np.radians(cam.mount_rpy_deg))
        self.t_body_camera_m = np.asarray(cam.position_m, dtype=np.float64)
        # OpenGL rows run bottom-up: the water model works on the buffers as read, with the
        # ray factor (and the noise bank) stored bottom-up too; only the 8-bit result is flipped
        self._ray_up = np.ascontiguousarray(
            ray_length_factor(K_render, cam.width_px, cam.height_px)[::-1]
        )
        # the offscreen buffer's multisampling is fixed when the context is made
        model.vis.quality.offsamples = o.antialias_samples
        self._gl = mujoco.GLContext(cam.width_px, cam.height_px)
        self._gl.make_current()
        self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._con)
        self._con.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self.texture_filter = cfg.sim.render.texture_filter
        if self.texture_filter != "trilinear":  # MuJoCo's own filter otherwise
            self._set_texture_filter(_MIN_FILTERS[self.texture_filter])
        self._scene = mujoco.MjvScene(model, maxgeom=10000)
        self.set_optics(o)
        self._rect = mujoco.MjrRect(0, 0, cam.width_px, cam.height_px)
        self._mjcam = mujoco.MjvCamera()
        self._mjcam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._mjcam.fixedcamid = self._cam_id
        self._option = mujoco.MjvOption()
        self._option.geomgroup[_CULLED_GROUP] = 0
        # the geoms drawn at all (the others need no view test) and their fixed bounds
        drawn = [bool(self._option.geomgroup[g]) if 0 <= g < 6 else False for g in model.geom_group]
        ids = np.flatnonzero(drawn)
        is_box = np.asarray(model.geom_type)[ids] == int(mujoco.mjtGeom.mjGEOM_BOX)
        self._drawn_ids = ids
        self._fixed_bounds = (
            np.where(is_box[:, None], np.asarray(model.geom_size)[ids], 0.0),
            np.asarray(model.geom_rbound, dtype=np.float64)[ids],
            is_box,
        )
        self._aspect = cam.width_px / cam.height_px
        # opaque visual rectangles that hide what lies behind them (behind_rectangle)
        self._occluders = [
            g
            for g in (mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in occluders)
            if g >= 0 and opaque_plane(model, g)
        ]
        self._occluder_half = np.ascontiguousarray(np.asarray(model.geom_size)[self._occluders, :2])
        self._cull_out = np.zeros(len(ids), dtype=bool)
        self._cull_kernel = compiled_culling()  # compiled now, not on the first frame
        self._rgb = np.empty((cam.height_px, cam.width_px, 3), dtype=np.uint8)
        self._depth = np.empty((cam.height_px, cam.width_px), dtype=np.float32)
        # work buffers of the per-pixel passes, reused by every frame (see render_image)
        hw3 = (cam.height_px, cam.width_px, 3)
        sw = min(_STRIP_ROWS, cam.height_px), cam.width_px
        self._img = np.empty(hw3, dtype=np.float32)
        self._img_remap = np.empty(hw3, dtype=np.float32)
        self._strip_t = np.empty((sw[0], 3 * sw[1]), dtype=np.float32)
        self._row_f32 = np.empty(3 * cam.width_px, dtype=np.float32)
        self._img_rows = self._img.reshape(cam.height_px, 3 * cam.width_px)
        self._kernels = load_pixel_kernels()  # compiled now, not on the first frame
        self._pad = 32
        self.reset(self._rng)
        self.frames_rendered = 0
        self._closed = False

    def reset(self, rng: np.random.Generator) -> None:
        """Re-seed the pixel noise (a new run)."""
        self._rng = rng
        # sensor noise: a fixed bank of unit normals, cropped at a random offset per frame
        noise = rng.standard_normal(
            (self.height_px + self._pad, self.width_px + self._pad, 3), dtype=np.float32
        )
        self._noise_up = np.ascontiguousarray(noise[::-1])  # bottom-up, like the GL buffers
        self._noise_rows = self._noise_up.reshape(self._noise_up.shape[0], -1)

    @property
    def optics(self) -> WaterOpticsConfig:
        """The water optics in use."""
        return self._optics

    def set_optics(self, optics: WaterOpticsConfig) -> None:
        """Use other water optics (turbidity, attenuation, noise...) from the next frame on.

        Writes the clipping and fog distances into the model (MuJoCo scales them by the
        model extent) and the render flags into the scene.
        """
        o = optics
        self._optics = o
        m = self._model
        extent = float(m.stat.extent)
        m.vis.map.znear = o.near_clip_m / extent
        m.vis.map.zfar = o.far_clip_m / extent
        m.vis.map.fogstart = 0.0
        m.vis.map.fogend = o.visibility_m() / extent
        m.vis.rgba.fog[:3] = o.veiling_light_rgb
        m.vis.rgba.haze[:3] = o.veiling_light_rgb
        # the OpenGL context copied the fog settings when it was made
        self._con.fogStart = float(m.vis.map.fogstart * extent)
        self._con.fogEnd = float(m.vis.map.fogend * extent)
        self._con.fogRGBA[:3] = o.veiling_light_rgb
        # depth buffer -> metric depth (reverse-Z buffer, as mujoco.Renderer converts it)
        n, f = o.near_clip_m, o.far_clip_m
        c = -(f + n) / (f - n)
        d = -2.0 * f * n / (f - n)
        self._zc, self._zd = -0.5 * c - 0.5, -0.5 * d
        self._zc32 = np.float32(self._zc)  # as cv2.add(depth, zc) casts it
        self._range_num = self._ray_up * np.float32(self._zd)  # range = ray zd / (depth + zc)
        self._tables = _WaterTables(o)
        # the veiling light per channel repeated along an image row (rows of 3 W values)
        self._veil_row = np.tile(self._tables.veil32, self.width_px)
        self._neg_veil_row = np.tile(self._tables.neg_veil32, self.width_px)
        # exponent of the transmission per channel: -beta_c r = (-beta_c ray zd) / (depth + zc)
        self._expo_num = np.asarray(
            cv2.multiply(cv2.merge([self._range_num] * 3), self._tables.neg_beta),
            dtype=np.float32,
        )
        self._expo_rows = self._expo_num.reshape(self.height_px, -1)
        F = mujoco.mjtRndFlag
        self._scene.flags[F.mjRND_SHADOW] = o.shadows
        self._scene.flags[F.mjRND_REFLECTION] = False
        self._scene.flags[F.mjRND_SKYBOX] = False  # the tank walls enclose the view
        self._scene.flags[F.mjRND_HAZE] = False
        self._scene.flags[F.mjRND_FOG] = o.model == "mujoco_fog"

    # -- low level ---------------------------------------------------------------------------

    def _set_texture_filter(self, gl_min_filter: int) -> None:
        """Minification filter of the context's 2-D textures (``sim.render.texture_filter``)."""
        from OpenGL import GL  # MuJoCo's own dependency, behind mujoco.GLContext

        self._gl.make_current()
        for k in range(self._model.ntex):
            if int(self._model.tex_type[k]) == int(mujoco.mjtTexture.mjTEXTURE_2D):
                GL.glBindTexture(GL.GL_TEXTURE_2D, int(self._con.texture[k]))
                GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MIN_FILTER, gl_min_filter)
        GL.glBindTexture(GL.GL_TEXTURE_2D, 0)

    def _apply_mount(self) -> None:
        pos, quat, fovy = self._mount
        self._model.cam_fovy[self._cam_id] = fovy
        if self._on_vehicle:
            self._model.cam_pos[self._cam_id] = pos
            self._model.cam_quat[self._cam_id] = quat

    def _render_pass(self, data: mujoco.MjData, depth: bool, segment: bool = False) -> None:
        if self._closed:
            raise RuntimeError("CameraRenderer used after close()")
        self._apply_mount()  # (another renderer on the same model may have changed it)
        # make the camera pose current for data.qpos (mj_step leaves kinematics one step old)
        mujoco.mj_kinematics(self._model, data)
        mujoco.mj_camlight(self._model, data)
        self._gl.make_current()
        # geoms the camera cannot see (wholly outside the view or behind the target) are left
        # out of the scene, moved to a hidden group while it is built: with software OpenGL
        # their vertices and depth-rejected fragments cost ~1 ms a frame near the panel
        groups = self._model.geom_group
        culled = self._culled(data)
        saved = groups[culled]
        groups[culled] = _CULLED_GROUP
        try:
            mujoco.mjv_updateScene(
                self._model,
                data,
                self._option,
                None,
                self._mjcam,
                mujoco.mjtCatBit.mjCAT_ALL.value,
                self._scene,
            )
        finally:
            groups[culled] = saved
        F = mujoco.mjtRndFlag
        saved = self._scene.flags.copy()
        if segment:
            self._scene.flags[F.mjRND_SEGMENT] = True
            self._scene.flags[F.mjRND_IDCOLOR] = True
        try:
            mujoco.mjr_render(self._rect, self._scene, self._con)
        finally:
            np.copyto(self._scene.flags, saved)
        mujoco.mjr_readPixels(self._rgb, self._depth if depth else None, self._rect, self._con)

    def _culled(self, data: mujoco.MjData) -> NDArray[np.intp]:
        """Ids of drawn geoms the camera cannot see (:mod:`sim.view_culling`, compiled)."""
        m, c, o, ids = self._model, self._cam_id, self._optics, self._drawn_ids
        tv = math.tan(math.radians(0.5 * float(m.cam_fovy[c])))
        half, radii, is_box = self._fixed_bounds
        occ = self._occluders
        self._cull_kernel(
            data.geom_xpos, data.geom_xmat, ids, half, radii, is_box,
            data.cam_xpos[c], data.cam_xmat[c].reshape(3, 3), tv * self._aspect, tv,
            float(o.far_clip_m), float(o.near_clip_m),
            data.geom_xpos[occ], data.geom_xmat[occ], self._occluder_half, self._cull_out,
        )  # fmt: skip
        culled: NDArray[np.intp] = ids[self._cull_out]
        return culled

    def _culled_numpy(self, data: mujoco.MjData) -> NDArray[np.intp]:
        """:meth:`_culled` with the numpy functions of :mod:`sim.view_culling` (reference)."""
        m, c, o, ids = self._model, self._cam_id, self._optics, self._drawn_ids
        tv = math.tan(math.radians(0.5 * float(m.cam_fovy[c])))
        fov = (tv * self._aspect, tv)
        half, radii, is_box = self._fixed_bounds
        bounds = GeomBounds(
            data.geom_xpos[ids], data.geom_xmat[ids].reshape(-1, 3, 3), half, radii, is_box
        )
        cam_pos, cam_mat = data.cam_xpos[c], data.cam_xmat[c].reshape(3, 3)
        hiders = []
        for k, g in enumerate(self._occluders):
            planes = rectangle_planes(
                cam_pos,
                cam_mat,
                fov,
                data.geom_xpos[g],
                data.geom_xmat[g].reshape(3, 3),
                (float(self._occluder_half[k, 0]), float(self._occluder_half[k, 1])),
                o.near_clip_m,
            )
            if planes is not None:
                hiders.append(planes)
        view = view_planes(cam_pos, cam_mat, fov, o.far_clip_m)
        culled: NDArray[np.intp] = ids[cannot_see(bounds, view, hiders)]
        return culled

    def _range_up_m(self) -> NDArray[np.float32]:
        """Range [m] of the depth buffer as read (rows bottom-up)."""
        den = cv2.add(self._depth, self._zc)  # metric depth = zd / (depth + zc)
        return np.asarray(cv2.divide(self._range_num, den), dtype=np.float32)

    def _transmission_up(self) -> NDArray:
        """exp(-beta_c r) of the depth buffer as read, (H, W, 3) (rows bottom-up)."""
        den = cv2.add(self._depth, self._zc)
        return cv2.exp(cv2.divide(self._expo_num, cv2.merge([den, den, den])))

    def _range_m(self) -> NDArray[np.float32]:
        return np.ascontiguousarray(self._range_up_m()[::-1])

    # -- public --------------------------------------------------------------------------------

    def render_range(self, data: mujoco.MjData) -> NDArray[np.float32]:
        """Range from the camera centre to the surface seen by each pixel, (H, W) [m] (of the
        rendered pinhole, before a plant's intrinsic resampling)."""
        self._render_pass(data, depth=True)
        return self._range_m()

    def render_geom_ids(self, data: mujoco.MjData) -> NDArray[np.int32]:
        """Id of the geom seen by each pixel (-1 = none), (H, W): ground-truth labels (of the
        rendered pinhole, before a plant's intrinsic resampling)."""
        self._render_pass(data, depth=False, segment=True)
        seg = self._rgb[::-1].astype(np.int32)
        segid = seg[:, :, 0] + seg[:, :, 1] * 256 + seg[:, :, 2] * 65536
        ng = self._scene.ngeom
        lut = np.full(ng + 1, -1, dtype=np.int32)
        for i in range(ng):
            g = self._scene.geoms[i]
            if g.segid >= 0 and g.objtype == int(mujoco.mjtObj.mjOBJ_GEOM):
                lut[g.segid + 1] = g.objid
        return lut[np.clip(segid, 0, ng)]

    def render_image(self, data: mujoco.MjData) -> NDArray[np.uint8]:
        """The camera image (H, W, 3) RGB uint8 for the current state of ``data``.

        The per-pixel passes (water model, noise, rounding) run on strips of rows that stay
        in the cache, on the buffers as read (rows bottom-up), as the compiled kernels of
        :mod:`sim.pixel_kernels`, which write the 8-bit result straight into the returned
        (new) array, rows top-down. Their float32 arithmetic is that of the OpenCV passes of
        :func:`underwater_image` / ``_water`` and ``cv2.scaleAdd`` / ``cv2.convertScaleAbs``,
        bit for bit.
        """
        self._render_pass(data, depth=self._optics.model == "beer_lambert")
        self.frames_rendered += 1
        return self._image_from_buffers()

    def _image_from_buffers(self) -> NDArray[np.uint8]:
        """The per-pixel passes of :meth:`render_image` on the buffers of the last pass (a new
        noise crop is drawn)."""
        o = self._optics
        water = o.model == "beer_lambert"
        h, w = self.height_px, self.width_px
        w3 = 3 * w
        has_noise = o.pixel_noise_std > 0.0
        bank_row, bank_col3 = self._pad, 0  # no noise: any crop of the bank (unused)
        if has_noise:
            i, j = (int(v) for v in self._rng.integers(0, self._pad, size=2))
            # rows pad - i ... of the flipped bank are rows i ... of the top-down one
            bank_row, bank_col3 = self._pad - i, 3 * j
        std = np.float32(o.pixel_noise_std)
        kern, tb, bank = self._kernels, self._tables, self._noise_rows
        fused = SCALEADD_FUSED
        rgb = self._rgb.reshape(h, w3)
        out = np.empty((h, w, 3), dtype=np.uint8)  # the frame's own image (consumers keep it)
        out_rows = out.reshape(h, w3)
        resample = self._remap is not None  # a remap needs the whole image before the noise
        for r0 in range(0, h, _STRIP_ROWS):
            r1 = min(h, r0 + _STRIP_ROWS)
            t = self._strip_t[: r1 - r0]
            if water:  # t = exp(-beta_c r), -beta_c r = (-beta_c ray zd) / (depth + zc)
                kern["exponent_rows"](
                    self._depth[r0:r1], self._zc32, self._expo_rows[r0:r1], self._row_f32, t
                )
                cv2.exp(t, dst=t)
            if not resample:
                kern["shade_rows"](
                    rgb[r0:r1], t, tb.lut_1d, self._neg_veil_row, self._veil_row, water,
                    bank, bank_row + r0, bank_col3, std, has_noise, fused, self._row_f32,
                    out_rows, r0,
                )  # fmt: skip
            elif water:
                kern["water_rows"](
                    rgb[r0:r1], t, tb.lut_1d, self._neg_veil_row, self._veil_row,
                    self._img_rows[r0:r1],
                )  # fmt: skip
            else:
                np.copyto(self._img_rows[r0:r1], rgb[r0:r1], casting="unsafe")
        if resample:  # the real camera's intrinsics (sim.plant.camera)
            assert self._remap is not None
            full = cv2.remap(
                self._img,
                self._remap[0],
                self._remap[1],
                cv2.INTER_LINEAR,
                dst=self._img_remap,
                borderMode=cv2.BORDER_REPLICATE,
            ).reshape(h, w3)
            for r0 in range(0, h, _STRIP_ROWS):
                r1 = min(h, r0 + _STRIP_ROWS)
                kern["finish_rows"](
                    full[r0:r1], bank, bank_row + r0, bank_col3, std, has_noise, fused,
                    out_rows, r0,
                )  # fmt: skip
        return out

    def render(self, data: mujoco.MjData, stamp_s: float) -> CameraFrame:
        """A :class:`CameraFrame` of the current state, stamped ``stamp_s`` [s]."""
        if not math.isfinite(stamp_s):
            raise ValueError(f"stamp_s must be finite, is {stamp_s}")
        return CameraFrame(
            stamp_s=float(stamp_s),
            image=self.render_image(data),
            K=self.K.copy(),
            R_body_camera=self.R_body_camera.copy(),
            t_body_camera_m=self.t_body_camera_m.copy(),
        )

    def close(self) -> None:
        """Free the OpenGL context (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._con.free()
        self._gl.free()

    def __enter__(self) -> CameraRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
