"""The simulated plant: the on-board model ``vehicle`` with the deviations of ``sim.plant``.

Pure functions, used by :class:`sim.simulator.Simulator`, :class:`sim.sensors.SensorSuite` and
:class:`sim.camera.CameraRenderer`. With the default (all-zero) ``sim.plant`` every function
returns the model unchanged — the very same objects — so the ``nominal`` plant is the
simulator as it was before plants existed (``tests/sim/test_plant_nominal.py``).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from iauv_toolbox.config.plant import CameraPlantConfig, PlantConfig
from iauv_toolbox.config.vehicle import CameraConfig, VehicleConfig
from iauv_toolbox.geometry.camera import camera_matrix
from iauv_toolbox.geometry.rotations import rpy_to_matrix

FloatArray = NDArray[np.float64]


def _scaled(values: tuple[float, ...], fracs: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(v * (1.0 + f) for v, f in zip(values, fracs, strict=True))


def plant_vehicle(vehicle: VehicleConfig, plant: PlantConfig) -> VehicleConfig:
    """The simulated vehicle's physical parameters: ``vehicle`` with the plant's errors.

    Mass, inertia, added mass, damping, centre of buoyancy, net buoyancy, thruster time
    constants and dead band. The camera and the geometry stay the model's (the renderer applies
    the camera's errors). Returns ``vehicle`` itself when nothing physical deviates.
    """
    nominal = PlantConfig()
    physical = plant.model_copy(update={"camera": nominal.camera})
    physical = physical.model_copy(
        update={
            "dvl_misalignment_rpy_deg": nominal.dvl_misalignment_rpy_deg,
            "ahrs_heading_bias_near_panel_deg": 0.0,
            "ahrs_heading_bias_half_distance_m": nominal.ahrs_heading_bias_half_distance_m,
            "compute_latency_s": 0.0,
            "thrusters": plant.thrusters.model_copy(update={"gain": ()}),
        }
    )
    if physical == nominal:
        return vehicle
    th = plant.thrusters
    thrusters = tuple(
        t.model_copy(update={"time_constant_s": t.time_constant_s * (1.0 + th.time_constant_frac)})
        for t in vehicle.thrusters
    )
    model = vehicle.thruster_model
    if th.deadband is not None:
        model = model.model_copy(update={"deadband": th.deadband})
    cb = tuple(
        c + d
        for c, d in zip(
            vehicle.center_of_buoyancy_m, plant.center_of_buoyancy_offset_m, strict=True
        )
    )
    return vehicle.model_copy(
        update={
            "mass_kg": vehicle.mass_kg * (1.0 + plant.mass_frac),
            "inertia_kg_m2": _scaled(vehicle.inertia_kg_m2, plant.inertia_frac),
            "added_mass": _scaled(vehicle.added_mass, plant.added_mass_frac),
            "damping_linear": _scaled(vehicle.damping_linear, plant.damping_linear_frac),
            "damping_quadratic": _scaled(vehicle.damping_quadratic, plant.damping_quadratic_frac),
            "center_of_buoyancy_m": cb,
            "net_buoyancy_n": vehicle.net_buoyancy_n + plant.net_buoyancy_offset_n,
            "thrusters": thrusters,
            "thruster_model": model,
        }
    )


def thruster_gains(plant: PlantConfig, n: int) -> FloatArray | None:
    """Produced / modelled force per thruster (n,), or None when all are exactly 1."""
    g = plant.thrusters.gain
    if not g or all(x == 1.0 for x in g):
        return None
    if len(g) != n:
        raise ValueError(f"sim.plant.thrusters.gain has {len(g)} entries for {n} thrusters")
    return np.array(g, dtype=np.float64)


def heading_bias_near_panel_rad(plant: PlantConfig, distance_m: float) -> float:
    """Compass heading bias with the vehicle centre ``distance_m`` from the target [rad].

    ``b0 / (1 + (d / d_half)^3)``: the steel structure's field falls off like a dipole's far
    from it and saturates near it.
    """
    b0 = plant.ahrs_heading_bias_near_panel_deg
    if b0 == 0.0:
        return 0.0
    x = distance_m / plant.ahrs_heading_bias_half_distance_m
    return math.radians(b0) / (1.0 + x**3)


def dvl_misalignment(plant: PlantConfig) -> FloatArray | None:
    """Rotation DVL axes -> body axes (3, 3), or None when the DVL is aligned.

    The DVL measures its mount's velocity in its own axes, ``R^T v``, which the software
    takes for body axes.
    """
    rpy = plant.dvl_misalignment_rpy_deg
    if not any(rpy):
        return None
    return rpy_to_matrix(*np.radians(rpy))


def real_camera(cam: CameraConfig, cp: CameraPlantConfig) -> CameraConfig:
    """The camera's real mount (position and orientation with the plant's offsets)."""
    if not any(cp.position_offset_m) and not any(cp.rotation_offset_deg):
        return cam
    pos = tuple(a + b for a, b in zip(cam.position_m, cp.position_offset_m, strict=True))
    rpy = tuple(a + b for a, b in zip(cam.mount_rpy_deg, cp.rotation_offset_deg, strict=True))
    return cam.model_copy(update={"position_m": pos, "mount_rpy_deg": rpy})


def intrinsics_deviate(cp: CameraPlantConfig) -> bool:
    """True when the real camera's intrinsics differ from the calibrated pinhole."""
    return (
        cp.focal_length_frac != 0.0
        or any(cp.principal_point_offset_px)
        or any(cp.radial_distortion)
    )


def real_camera_matrix(cam: CameraConfig, cp: CameraPlantConfig) -> FloatArray:
    """The real camera's K: calibrated focal length and principal point with the errors."""
    K = camera_matrix(cam.hfov_deg, cam.width_px, cam.height_px)
    K[0, 0] *= 1.0 + cp.focal_length_frac
    K[1, 1] *= 1.0 + cp.focal_length_frac
    K[0, 2] += cp.principal_point_offset_px[0]
    K[1, 2] += cp.principal_point_offset_px[1]
    return K


def distortion_remap(
    cam: CameraConfig, cp: CameraPlantConfig
) -> tuple[float, NDArray[np.float32], NDArray[np.float32]]:
    """How to turn a rendered pinhole image into the real camera's image.

    Returns ``(render_hfov_deg, map_x, map_y)``: render a centred pinhole image of
    ``render_hfov_deg`` (wide enough that every real pixel's ray falls inside it), then
    ``cv2.remap(render, map_x, map_y)`` gives the image of the real camera (its K from
    :func:`real_camera_matrix`, radial distortion ``x_d = x (1 + k1 r^2 + k2 r^4)``). The maps
    are in OpenCV's array coordinates, rows top-down (pixel ``i`` has centre ``i + 0.5`` in
    K's coordinates, as :func:`~iauv_toolbox.geometry.camera.camera_matrix` defines them).
    """
    w, h = cam.width_px, cam.height_px
    K_real = real_camera_matrix(cam, cp)
    dist = np.array([cp.radial_distortion[0], cp.radial_distortion[1], 0.0, 0.0])
    u, v = np.meshgrid(np.arange(w, dtype=np.float64) + 0.5, np.arange(h, dtype=np.float64) + 0.5)
    pts = np.stack([u, v], axis=-1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
    norm = cv2.undistortPoints(pts, K_real, dist, None, None, None, crit).reshape(h, w, 2)
    # widest normalised ray of any real pixel -> focal length of a render that contains it
    f_cal = camera_matrix(cam.hfov_deg, w, h)[0, 0]
    fx_max = (0.5 * w - 0.5) / float(np.max(np.abs(norm[..., 0])))
    fy_max = (0.5 * h - 0.5) / float(np.max(np.abs(norm[..., 1])))
    f_r = min(f_cal, fx_max, fy_max)
    hfov = math.degrees(2.0 * math.atan(0.5 * w / f_r))
    map_x = (f_r * norm[..., 0] + 0.5 * w - 0.5).astype(np.float32)
    map_y = (f_r * norm[..., 1] + 0.5 * h - 0.5).astype(np.float32)
    return hfov, map_x, map_y


__all__ = [
    "distortion_remap",
    "dvl_misalignment",
    "heading_bias_near_panel_rad",
    "intrinsics_deviate",
    "plant_vehicle",
    "real_camera",
    "real_camera_matrix",
    "thruster_gains",
]
