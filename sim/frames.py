"""NED/FRD <-> MuJoCo conversions: the ONLY place the two conventions meet.

The toolbox works in NED (world) and FRD (body: x forward, y starboard, z down). MuJoCo is
z-up, so the simulator builds its model in

* MuJoCo world = (x = north, y = -east, z = -down)  (a NWU frame),
* MuJoCo body  = (x = forward, y = -starboard, z = -down)  (FLU).

Both maps are the same reflection-free rotation ``F = diag(1, -1, -1)`` (a half turn about
x), so ``v_mj = F v`` for vectors in either frame, ``R_mj = F R F`` for body-to-world
rotations and the quaternion ``(w, x, y, z)`` becomes ``(w, x, -y, -z)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

#: The half turn about x relating NED/FRD to MuJoCo's NWU/FLU (its own inverse).
F = np.diag([1.0, -1.0, -1.0])
_FLIP = np.array([1.0, -1.0, -1.0])
_QFLIP = np.array([1.0, 1.0, -1.0, -1.0])


def _vec3(v: ArrayLike, name: str) -> FloatArray:
    a = np.asarray(v, dtype=np.float64)
    if a.shape[-1:] != (3,):
        raise ValueError(f"{name} must have a last dimension of 3, has shape {a.shape}")
    return a


def ned_to_mj(v: ArrayLike) -> FloatArray:
    """NED (or FRD body) vector(s), shape (..., 3), to MuJoCo world (or body) coordinates."""
    return _vec3(v, "vector") * _FLIP


def mj_to_ned(v: ArrayLike) -> FloatArray:
    """MuJoCo world (or body) vector(s), shape (..., 3), to NED (or FRD body)."""
    return _vec3(v, "vector") * _FLIP


# the same map both ways, named for the reader
frd_to_mj = ned_to_mj
mj_to_frd = mj_to_ned


def rot_ned_to_mj(R: ArrayLike) -> FloatArray:
    """Body(FRD)-to-NED rotation matrix (3, 3) -> MuJoCo body-to-world rotation."""
    M = np.asarray(R, dtype=np.float64)
    if M.shape != (3, 3):
        raise ValueError(f"R must be (3, 3), is {M.shape}")
    return F @ M @ F


def rot_mj_to_ned(R: ArrayLike) -> FloatArray:
    """MuJoCo body-to-world rotation (3, 3) -> body(FRD)-to-NED rotation matrix."""
    return rot_ned_to_mj(R)


def quat_ned_to_mj(q: ArrayLike) -> FloatArray:
    """Quaternion (w, x, y, z) of a FRD-to-NED rotation -> MuJoCo body quaternion."""
    a = np.asarray(q, dtype=np.float64)
    if a.shape != (4,):
        raise ValueError(f"quaternion must have shape (4,), has {a.shape}")
    return a * _QFLIP


def quat_mj_to_ned(q: ArrayLike) -> FloatArray:
    """MuJoCo body quaternion (w, x, y, z) -> quaternion of the FRD-to-NED rotation."""
    return quat_ned_to_mj(q)


def matrix_to_quat(R: ArrayLike) -> FloatArray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (3, 3)."""
    import mujoco

    M = np.ascontiguousarray(np.asarray(R, dtype=np.float64).reshape(9))
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, M)
    return q if q[0] >= 0 else -q


def quat_to_matrix(q: ArrayLike) -> FloatArray:
    """Rotation matrix (3, 3) of a quaternion (w, x, y, z) (normalised first)."""
    a = np.asarray(q, dtype=np.float64)
    if a.shape != (4,):
        raise ValueError(f"quaternion must have shape (4,), has {a.shape}")
    a = a / np.linalg.norm(a)
    w, x, y, z = a
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
