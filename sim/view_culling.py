"""Which geoms a camera cannot see: wholly outside its view, or wholly hidden behind an
opaque rectangle (the panel's target). The renderer leaves those out of the scene: with
software OpenGL every geom drawn costs its vertices and its depth-rejected fragments even
when none of them reaches a pixel, and leaving out only such geoms leaves the image as it is.

Every test asks whether a geom lies wholly in a half-space ``{x : w . x > h}``, that is
whether its lowest point along ``w`` lies above ``h``. The lowest point is exact for boxes
(``w . c - sum_i |w . R_i| s_i``, with the box's axes ``R_i`` and half sizes ``s_i``) and for
the rest taken from MuJoCo's bounding sphere (``w . c - r``). A geom is culled only with a
margin (:data:`SLACK`): one that grazes a boundary is kept.

The numpy functions state the tests; the renderer runs :func:`cannot_see_py`, the same tests
as plain loops compiled with numba (:func:`compiled`, ~15 us a frame where the numpy calls
spent a few hundred), which ``tests/sim/test_view_culling.py`` holds equal to them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Relative and absolute margin of every test [-], [m].
SLACK = (0.01, 1e-3)


@dataclass(frozen=True)
class GeomBounds:
    """World-frame bounds of a model's geoms for one state.

    ``centers`` (N, 3) [m], ``axes`` (N, 3, 3) (columns: the geom's axes), ``half`` (N, 3)
    box half sizes [m] (zeros for other geoms), ``radii`` (N,) bounding-sphere radii [m]
    (0: a plane, never culled) and ``is_box`` (N,).
    """

    centers: FloatArray
    axes: FloatArray
    half: FloatArray
    radii: FloatArray
    is_box: BoolArray

    @classmethod
    def of(cls, model: mujoco.MjModel, data: mujoco.MjData) -> GeomBounds:
        """The bounds of ``data``'s current positions (after ``mj_kinematics``)."""
        is_box = np.asarray(model.geom_type) == int(mujoco.mjtGeom.mjGEOM_BOX)
        half = np.where(is_box[:, None], np.asarray(model.geom_size), 0.0)
        return cls(
            centers=np.asarray(data.geom_xpos),
            axes=np.asarray(data.geom_xmat).reshape(-1, 3, 3),
            half=half,
            radii=np.asarray(model.geom_rbound, dtype=np.float64),
            is_box=is_box,
        )

    def lowest(self, normals: FloatArray, offsets: FloatArray) -> FloatArray:
        """(N, K) lowest value of ``normals[k] . x - offsets[k]`` over each geom, less the
        margin (a geom lies wholly in half-space k when this is > 0)."""
        low = self.centers @ normals.T - offsets
        ext = np.empty_like(low)
        ext[:] = self.radii[:, None]
        box = np.flatnonzero(self.is_box)
        if len(box):  # sum_i |w . R_i| s_i, (nb, 3, K) -> (nb, K)
            proj = np.abs(np.matmul(self.axes[box].transpose(0, 2, 1), normals.T))
            ext[box] = np.sum(proj * self.half[box][:, :, None], axis=1)
        return low - (1.0 + SLACK[0]) * ext - SLACK[1]


def view_planes(
    cam_pos: FloatArray, cam_mat: FloatArray, tan_half_fov: tuple[float, float], far_m: float
) -> tuple[FloatArray, FloatArray]:
    """Outward normals ``w`` (6, 3) and offsets ``h`` (6,) of a MuJoCo camera's view
    boundaries (outside: ``w . x > h``): behind the camera, beyond ``far_m`` [m], and the
    four side planes (outside one: ``+-x cos a - depth sin a > 0`` in the camera frame).

    ``cam_mat`` columns are the camera's x (right), y (up) and z (backwards) axes.
    """
    w = _view_normals_cam(*tan_half_fov) @ cam_mat.T
    h = w @ cam_pos
    h[1] += far_m
    return w, h


def _view_normals_cam_py(th: float, tv: float) -> FloatArray:
    """The normals of :func:`view_planes` in the camera frame (x right, y up, z back)."""
    ch, cv = 1.0 / math.sqrt(1.0 + th * th), 1.0 / math.sqrt(1.0 + tv * tv)
    return np.array(
        [
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -1.0],
            [ch, 0.0, th * ch],
            [-ch, 0.0, th * ch],
            [0.0, cv, tv * cv],
            [0.0, -cv, tv * cv],
        ]
    )


def outside_view(
    bounds: GeomBounds,
    cam_pos: FloatArray,
    cam_mat: FloatArray,
    tan_half_fov: tuple[float, float],
    far_m: float,
) -> BoolArray:
    """Geoms wholly behind the camera, beyond the far plane or beyond a side of the view.

    Parameters
    ----------
    bounds : GeomBounds
        The geoms.
    cam_pos, cam_mat : (3,), (3, 3) float
        Camera position [m] and orientation (columns: x right, y up, z backwards).
    tan_half_fov : (float, float)
        Tangents of the horizontal and vertical half fields of view [-].
    far_m : float
        Far clipping distance [m].

    Returns
    -------
    (N,) bool
    """
    return cannot_see(bounds, view_planes(cam_pos, cam_mat, tan_half_fov, far_m), [])


def rectangle_planes(
    cam_pos: FloatArray,
    cam_mat: FloatArray,
    tan_half_fov: tuple[float, float],
    rect_pos: FloatArray,
    rect_mat: FloatArray,
    half_size: tuple[float, float],
    near_m: float,
) -> tuple[FloatArray, FloatArray] | None:
    """Half-spaces (normals, offsets) whose intersection an opaque rectangle hides from the
    camera, or None when it hides nothing (see :func:`behind_rectangle`)."""
    n = rect_mat[:, 2]
    side = float(n @ (cam_pos - rect_pos))
    # the nearest depth (along the view axis) of a point of its plane within the view
    nearest_depth = abs(side) / math.sqrt(1.0 + tan_half_fov[0] ** 2 + tan_half_fov[1] ** 2)
    if nearest_depth <= near_m + SLACK[1]:  # edge-on, or close enough to be clipped
        return None
    away = -n if side > 0.0 else n
    if _covers_view(cam_pos, cam_mat, tan_half_fov, rect_pos, rect_mat, half_size):
        return away[None, :], np.array([away @ rect_pos])
    # planes through the camera and each edge: normals V_i x V_(i+1) of the corner rays
    uv = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]]) * half_size
    V = rect_pos - cam_pos + uv @ rect_mat[:, :2].T
    W = V[[1, 2, 3, 0]]
    edge = V[:, [1, 2, 0]] * W[:, [2, 0, 1]] - V[:, [2, 0, 1]] * W[:, [1, 2, 0]]
    edge /= np.linalg.norm(edge, axis=1)[:, None]
    edge *= np.sign(edge @ (rect_pos - cam_pos))[:, None]  # the inner side
    normals = np.vstack([away, edge])
    return normals, np.concatenate([[away @ rect_pos], edge @ cam_pos])


def cannot_see(
    bounds: GeomBounds,
    view: tuple[FloatArray, FloatArray],
    hiders: list[tuple[FloatArray, FloatArray]],
) -> BoolArray:
    """Geoms wholly outside one of the ``view`` half-spaces (:func:`view_planes`) or wholly
    inside all half-spaces of one of ``hiders`` (:func:`rectangle_planes`), (N,) bool;
    planes (radius 0) never. One matrix product for all tests."""
    parts = [view, *hiders]
    low = bounds.lowest(
        np.concatenate([w for w, _ in parts]), np.concatenate([h for _, h in parts])
    )
    k = len(view[1])
    out: BoolArray = np.any(low[:, :k] > 0.0, axis=1)
    for w, _ in hiders:
        out |= np.all(low[:, k : k + len(w)] > 0.0, axis=1)
        k += len(w)
    return out & (bounds.radii > 0.0)


def behind_rectangle(
    bounds: GeomBounds,
    cam_pos: FloatArray,
    cam_mat: FloatArray,
    tan_half_fov: tuple[float, float],
    rect_pos: FloatArray,
    rect_mat: FloatArray,
    half_size: tuple[float, float],
    near_m: float,
) -> BoolArray:
    """Geoms an opaque rectangle hides wholly from the camera.

    A geom is hidden when it lies wholly beyond the rectangle's plane (seen from the camera)
    and wholly inside the pyramid from the camera through the rectangle's edges: every ray
    from the camera to it meets the rectangle first, so the depth test would reject all its
    fragments. When the rectangle covers the whole view (every corner ray of the view
    meets it), lying beyond its plane is enough.

    Parameters
    ----------
    bounds : GeomBounds
        The geoms.
    cam_pos, cam_mat, tan_half_fov
        The camera, as :func:`outside_view`.
    rect_pos, rect_mat : (3,), (3, 3) float
        Rectangle centre [m] and orientation (columns: its two in-plane axes and normal).
    half_size : (float, float)
        Half extents along the two in-plane axes [m].
    near_m : float
        Near clipping distance [m]: a rectangle that close may be clipped, and hides nothing.

    Returns
    -------
    (N,) bool
    """
    planes = rectangle_planes(cam_pos, cam_mat, tan_half_fov, rect_pos, rect_mat, half_size, near_m)
    if planes is None:
        return np.zeros(len(bounds.radii), dtype=bool)
    none = (np.zeros((0, 3)), np.zeros(0))
    return cannot_see(bounds, none, [planes])


def _covers_view(
    cam_pos: FloatArray,
    cam_mat: FloatArray,
    tan_half_fov: tuple[float, float],
    rect_pos: FloatArray,
    rect_mat: FloatArray,
    half_size: tuple[float, float],
) -> bool:
    """Whether every corner ray of the view meets the rectangle (with the margin)."""
    n = rect_mat[:, 2]
    th, tv = tan_half_fov
    d = np.array([[th, tv, -1.0], [-th, tv, -1.0], [-th, -tv, -1.0], [th, -tv, -1.0]]) @ cam_mat.T
    den = d @ n
    if np.any(np.abs(den) < 1e-12):
        return False
    t = float(n @ (rect_pos - cam_pos)) / den
    if np.any(t <= 0.0):
        return False
    uv = (cam_pos - rect_pos + t[:, None] * d) @ rect_mat[:, :2]
    return bool(np.all(np.abs(uv) <= np.array(half_size) - SLACK[1]))


def opaque_plane(model: mujoco.MjModel, geom: int) -> bool:
    """Whether ``geom`` is a finite plane drawn fully opaque (colour alpha 1, textures
    without an alpha channel): a rectangle that can hide what lies behind it."""
    if int(model.geom_type[geom]) != int(mujoco.mjtGeom.mjGEOM_PLANE):
        return False
    if model.geom_size[geom, 0] <= 0.0 or model.geom_size[geom, 1] <= 0.0:
        return False
    mat = int(model.geom_matid[geom])
    alpha = float(model.mat_rgba[mat, 3]) if mat >= 0 else float(model.geom_rgba[geom, 3])
    tex = [int(t) for t in model.mat_texid[mat] if t >= 0] if mat >= 0 else []
    return alpha >= 1.0 and all(int(model.tex_nchannel[t]) < 4 for t in tex)


def cannot_see_py(
    xpos: FloatArray,
    xmat: FloatArray,
    ids: NDArray[np.intp],
    half: FloatArray,
    radii: FloatArray,
    is_box: BoolArray,
    cam_pos: FloatArray,
    cam_mat: FloatArray,
    th: float,
    tv: float,
    far_m: float,
    near_m: float,
    rect_pos: FloatArray,
    rect_mat: FloatArray,
    rect_half: FloatArray,
    out: BoolArray,
) -> None:
    """:func:`cannot_see` of :func:`view_planes` and the :func:`rectangle_planes` of each
    rectangle ``k`` (``rect_pos[k]``, ``rect_mat[k]`` (9,), ``rect_half[k]``) for the geoms
    ``ids`` of ``xpos`` / ``xmat`` (MuJoCo's ``geom_xpos``, ``geom_xmat``) into ``out``, in
    plain loops: what :func:`compiled` compiles (a frame's test in microseconds, where the
    numpy functions spend most of their time in call overhead)."""
    R = cam_mat
    wc = _view_normals_cam(th, tv)
    nk = rect_pos.shape[0]
    W = np.zeros((6 + 5 * nk, 3))
    H = np.zeros(6 + 5 * nk)
    for k in range(6):
        for j in range(3):
            W[k, j] = wc[k, 0] * R[j, 0] + wc[k, 1] * R[j, 1] + wc[k, 2] * R[j, 2]
        H[k] = W[k, 0] * cam_pos[0] + W[k, 1] * cam_pos[1] + W[k, 2] * cam_pos[2]
    H[1] += far_m
    first = np.zeros(nk, np.int64)  # first plane of each rectangle, -1: hides nothing
    count = np.zeros(nk, np.int64)
    row = 6
    for k in range(nk):
        rm = rect_mat[k].reshape(3, 3)
        wp, hp = _rectangle_planes_kernel(
            cam_pos, cam_mat, th, tv, rect_pos[k], rm, rect_half[k, 0], rect_half[k, 1], near_m
        )
        if wp.shape[0] == 0:
            first[k] = -1
            continue
        first[k] = row
        count[k] = wp.shape[0]
        for i in range(wp.shape[0]):
            W[row] = wp[i]
            H[row] = hp[i]
            row += 1
    for n in range(ids.shape[0]):
        out[n] = False
        if radii[n] <= 0.0:
            continue
        g = ids[n]
        c0, c1, c2 = xpos[g, 0], xpos[g, 1], xpos[g, 2]
        low = np.empty(row)
        for k in range(row):
            w0, w1, w2 = W[k, 0], W[k, 1], W[k, 2]
            if is_box[n]:
                ext = 0.0
                for i in range(3):  # |w . R_i| s_i, R_i the i-th column of the geom's frame
                    ext += (
                        abs(w0 * xmat[g, i] + w1 * xmat[g, 3 + i] + w2 * xmat[g, 6 + i])
                        * half[n, i]
                    )
            else:
                ext = radii[n]
            low[k] = w0 * c0 + w1 * c1 + w2 * c2 - H[k] - (1.0 + SLACK[0]) * ext - SLACK[1]
        for k in range(6):
            if low[k] > 0.0:
                out[n] = True
        for r in range(nk):
            if out[n] or first[r] < 0:
                continue
            inside = True
            for k in range(first[r], first[r] + count[r]):
                if low[k] <= 0.0:
                    inside = False
            out[n] = inside


def _rectangle_planes_kernel_py(
    cam_pos: FloatArray,
    cam_mat: FloatArray,
    th: float,
    tv: float,
    rect_pos: FloatArray,
    rect_mat: FloatArray,
    hx: float,
    hy: float,
    near_m: float,
) -> tuple[FloatArray, FloatArray]:
    """:func:`rectangle_planes` as loops; no planes (shape (0, 3)) when it hides nothing."""
    n = rect_mat[:, 2].copy()
    rel = rect_pos - cam_pos
    side = -(n[0] * rel[0] + n[1] * rel[1] + n[2] * rel[2])
    nearest = abs(side) / math.sqrt(1.0 + th * th + tv * tv)
    if nearest <= near_m + SLACK[1]:
        return np.zeros((0, 3)), np.zeros(0)
    away = -n if side > 0.0 else n
    h_away = away[0] * rect_pos[0] + away[1] * rect_pos[1] + away[2] * rect_pos[2]
    sx = np.array([1.0, -1.0, -1.0, 1.0])  # the corners, in order round the rectangle
    sy = np.array([1.0, 1.0, -1.0, -1.0])
    covers = True
    for i in range(4):
        dc = np.array([sx[i] * th, sy[i] * tv, -1.0])  # corner ray, camera frame
        d = np.zeros(3)
        for j in range(3):
            d[j] = cam_mat[j, 0] * dc[0] + cam_mat[j, 1] * dc[1] + cam_mat[j, 2] * dc[2]
        den = n[0] * d[0] + n[1] * d[1] + n[2] * d[2]
        if abs(den) < 1e-12:
            covers = False
            break
        t = (n[0] * rel[0] + n[1] * rel[1] + n[2] * rel[2]) / den
        if t <= 0.0:
            covers = False
            break
        q = t * d - rel
        qu = q[0] * rect_mat[0, 0] + q[1] * rect_mat[1, 0] + q[2] * rect_mat[2, 0]
        qv = q[0] * rect_mat[0, 1] + q[1] * rect_mat[1, 1] + q[2] * rect_mat[2, 1]
        if abs(qu) > hx - SLACK[1] or abs(qv) > hy - SLACK[1]:
            covers = False
            break
    if covers:
        w = np.zeros((1, 3))
        w[0] = away
        return w, np.array([h_away])
    w = np.zeros((5, 3))
    h = np.zeros(5)
    w[0] = away
    h[0] = h_away
    V = np.zeros((4, 3))
    for i in range(4):
        V[i] = rel + sx[i] * hx * rect_mat[:, 0] + sy[i] * hy * rect_mat[:, 1]
    for i in range(4):
        a, b = V[i], V[(i + 1) % 4]
        e = np.array(
            [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
        )
        e /= math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)
        if e[0] * rel[0] + e[1] * rel[1] + e[2] * rel[2] < 0.0:
            e = -e  # the inner side
        w[1 + i] = e
        h[1 + i] = e[0] * cam_pos[0] + e[1] * cam_pos[1] + e[2] * cam_pos[2]
    return w, h


# numba resolves these globals when it compiles a caller: :func:`compiled` sets them to their
# compiled versions first (as sim.pixel_kernels does)
_view_normals_cam = _view_normals_cam_py
_rectangle_planes_kernel = _rectangle_planes_kernel_py
_compiled: dict[str, Any] = {}


def compiled() -> Any:
    """:func:`cannot_see_py` compiled with numba (or read from its disk cache) on the first
    call."""
    if not _compiled:
        import numba

        jit = numba.njit(cache=True, nogil=True, error_model="numpy")
        g = globals()
        g["_view_normals_cam"] = jit(_view_normals_cam_py)
        g["_rectangle_planes_kernel"] = jit(_rectangle_planes_kernel_py)
        _compiled["cannot_see"] = jit(cannot_see_py)
    return _compiled["cannot_see"]


__all__ = [
    "SLACK",
    "GeomBounds",
    "behind_rectangle",
    "cannot_see",
    "cannot_see_py",
    "compiled",
    "opaque_plane",
    "outside_view",
    "rectangle_planes",
    "view_planes",
]
