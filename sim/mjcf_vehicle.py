"""MJCF of the vehicle: body ``vehicle`` with its free joint, geoms, sites, camera, thrusters.

Everything is built from the configuration and converted to MuJoCo's z-up frames with
:mod:`sim.frames` (MuJoCo body = x forward, y port, z up).

* Inertia: mass ``m + mean(added_mass[:3])`` and principal inertia ``I + added_mass[3:]`` at the
  body origin (the CG); see :mod:`sim.hydrodynamics` for why this is exact for the default
  isotropic added mass. The geoms carry no mass.
* Geoms (names = the configuration's names): hulls as capsules of the hull's radius and full
  length (a capsule's rounded ends stand in for the hull's nose and tail), frame boxes, probes
  as capsules from base to tip (the rounded end reaching exactly the tip). All are class
  ``vehicle``: ``contype=1 conaffinity=0``, so they collide with world geoms (whose
  ``conaffinity`` has bit 0 set) and nothing checks vehicle-vehicle pairs.
* Sites: ``thruster_<name>`` (thrust points), ``dvl``, ``<probe>_tip``, ``cb`` (centre of buoyancy).
* Camera ``front_camera`` at the configured mount, looking along the optical axis, vertical field
  of view from the configured horizontal one.
* Actuators (one per thruster, same order and names): force along the thruster direction at its
  site, ``filterexact`` dynamics with the thruster's time constant (the first-order lag), control
  range = the thruster's force limits, so ``ctrl`` is the commanded force [N] and ``act`` the
  produced one.
"""

from __future__ import annotations

import numpy as np

from iauv_toolbox.config import Config
from iauv_toolbox.geometry.camera import camera_to_body_rotation, vertical_fov_deg

from .frames import frd_to_mj
from .hydrodynamics import split_added_mass

VEHICLE_BODY = "vehicle"
FREE_JOINT = "vehicle_free"
CAMERA_NAME = "front_camera"
VEHICLE_CLASS = "vehicle"


def _f(v: np.ndarray | tuple[float, ...]) -> str:
    return " ".join(f"{float(x):.6g}" for x in v)


def vehicle_defaults_xml(cfg: Config) -> str:
    """``<default class="vehicle">`` for the vehicle's geoms."""
    s = cfg.sim
    return (
        f'<default class="{VEHICLE_CLASS}">'
        f'<geom contype="1" conaffinity="0" condim="3" friction="{s.vehicle_friction:.6g} 0.005 0.0001" '
        f'margin="{s.contact_margin_m:.6g}" mass="0" rgba="0.95 0.75 0.1 1"/>'
        f'<site size="0.02" rgba="1 0 0 0.6" group="4"/>'
        "</default>"
    )


def vehicle_body_xml(cfg: Config) -> str:
    """The ``<body name="vehicle">`` element (to go into ``<worldbody>``)."""
    v = cfg.vehicle
    split = split_added_mass(v.mass_kg, v.inertia_kg_m2, v.added_mass)
    parts = [
        f'<body name="{VEHICLE_BODY}" pos="0 0 -1" childclass="{VEHICLE_CLASS}">',
        f'<freejoint name="{FREE_JOINT}"/>',
        f'<inertial pos="0 0 0" mass="{split.body_mass_kg:.9g}" '
        f'diaginertia="{_f(split.body_inertia_kg_m2)}"/>',
    ]
    for h in v.hulls:
        c = np.array(h.center_m)
        half = max(h.length_m / 2.0 - h.radius_m, 1e-4)
        a = frd_to_mj(c - np.array([half, 0.0, 0.0]))
        b = frd_to_mj(c + np.array([half, 0.0, 0.0]))
        parts.append(
            f'<geom name="{h.name}" type="capsule" fromto="{_f(a)} {_f(b)}" size="{h.radius_m:.6g}"/>'
        )
    for fb in v.frame:
        parts.append(
            f'<geom name="{fb.name}" type="box" pos="{_f(frd_to_mj(fb.center_m))}" '
            f'size="{_f(fb.half_size_m)}" rgba="0.3 0.3 0.3 1"/>'
        )
    for pr in v.probes:
        base, tip = np.array(pr.base_m), np.array(pr.tip_m)
        axis = (tip - base) / np.linalg.norm(tip - base)
        end = tip - pr.radius_m * axis
        parts.append(
            f'<geom name="{pr.name}" type="capsule" fromto="{_f(frd_to_mj(base))} '
            f'{_f(frd_to_mj(end))}" size="{pr.radius_m:.6g}" rgba="0.8 0.8 0.85 1"/>'
        )
        parts.append(f'<site name="{pr.name}_tip" pos="{_f(frd_to_mj(tip))}"/>')
    for t in v.thrusters:
        parts.append(f'<site name="thruster_{t.name}" pos="{_f(frd_to_mj(t.position_m))}"/>')
    parts.append(f'<site name="dvl" pos="{_f(frd_to_mj(v.dvl_position_m))}"/>')
    parts.append(f'<site name="cb" pos="{_f(frd_to_mj(v.center_of_buoyancy_m))}"/>')
    cam = v.camera
    R_bc = camera_to_body_rotation(np.radians(cam.mount_rpy_deg))  # optical -> FRD body
    x_axis = frd_to_mj(R_bc @ np.array([1.0, 0.0, 0.0]))  # image right
    y_axis = frd_to_mj(R_bc @ np.array([0.0, -1.0, 0.0]))  # image up
    fovy = vertical_fov_deg(cam.hfov_deg, cam.width_px, cam.height_px)
    parts.append(
        f'<camera name="{CAMERA_NAME}" pos="{_f(frd_to_mj(cam.position_m))}" '
        f'xyaxes="{_f(x_axis)} {_f(y_axis)}" fovy="{fovy:.9g}"/>'
    )
    parts.append("</body>")
    return "\n".join(parts)


def actuators_xml(cfg: Config) -> str:
    """``<actuator>`` children: one force actuator per thruster with first-order lag."""
    out = []
    for t in cfg.vehicle.thrusters:
        gear = frd_to_mj(t.direction)
        out.append(
            f'<general name="{t.name}" site="thruster_{t.name}" gear="{_f(gear)} 0 0 0" '
            f'dyntype="filterexact" dynprm="{t.time_constant_s:.9g}" gaintype="fixed" '
            f'gainprm="1" biastype="none" ctrllimited="true" '
            f'ctrlrange="{-t.max_reverse_n:.9g} {t.max_forward_n:.9g}"/>'
        )
    return "\n".join(out)


def camera_fovy_deg(cfg: Config) -> float:
    """Vertical field of view of ``front_camera`` [deg]."""
    c = cfg.vehicle.camera
    return vertical_fov_deg(c.hfov_deg, c.width_px, c.height_px)


__all__ = [
    "CAMERA_NAME",
    "FREE_JOINT",
    "VEHICLE_BODY",
    "VEHICLE_CLASS",
    "actuators_xml",
    "camera_fovy_deg",
    "vehicle_body_xml",
    "vehicle_defaults_xml",
]
