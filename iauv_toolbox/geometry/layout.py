"""The docking layout: where vehicle, probes, camera, funnels and target are relative to each other.

Distances are from the vehicle's centre (body origin) to the target's surface, as in the paper
(§7). The vehicle in front of the panel at distance ``d`` with the docking heading sits at
panel-frame position ``(-d, 0, 0)`` with zero relative rotation.

:func:`check_layout` is run when the configuration loads and rejects a layout in which
the paper's procedure cannot work: at the 2.0 m approach point the camera must see the whole
target; at the 0.7 m pre-docking point the probe tips must be just short of the funnel mouths,
nothing else of the vehicle may touch the structure, and the camera must still see enough of
the target to detect it; seated, only the probes touch the funnels; and displaced by up to
``capture_factor`` times the mouth radius the hulls still clear the structure, so that only the
funnels decide whether the probes are captured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..config.vehicle import VehicleConfig
from ..config.world import PanelConfig
from .camera import camera_matrix, camera_to_body_rotation, project_points
from .rotations import rot_z

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Box:
    """Axis-aligned box in some frame, by its lower and upper corners [m]."""

    name: str
    lo: FloatArray
    hi: FloatArray

    def shifted(self, dx: float, dy: float = 0.0, dz: float = 0.0) -> Box:
        d = np.array([dx, dy, dz])
        return Box(self.name, self.lo + d, self.hi + d)

    def overlaps(self, other: Box, margin_m: float) -> bool:
        return bool(np.all(self.lo - margin_m < other.hi) and np.all(other.lo - margin_m < self.hi))


def panel_frame(panel: PanelConfig) -> tuple[FloatArray, FloatArray]:
    """Target-centre position (NED) [m] and panel-to-world rotation of the configured panel."""
    p = np.array([panel.pose.north_m, panel.pose.east_m, panel.pose.down_m])
    return p, rot_z(math.radians(panel.pose.yaw_deg))


def pose_in_front(panel: PanelConfig, distance_m: float) -> tuple[FloatArray, float]:
    """Vehicle position (NED) [m] and yaw [rad] at ``distance_m`` in front of the target."""
    p, R = panel_frame(panel)
    return p - distance_m * R[:, 0], math.radians(panel.pose.yaw_deg)


def probe_tip_x_m(vehicle: VehicleConfig) -> float:
    """Body x of the foremost probe tip [m]."""
    return max(pr.tip_m[0] for pr in vehicle.probes)


def docked_distance_m(vehicle: VehicleConfig, panel: PanelConfig) -> float:
    """Centre-to-target distance when the probe tips reach the funnel throats [m]."""
    g = panel.funnel_geometry
    return probe_tip_x_m(vehicle) - (g.mouth_setback_m + g.length_m)


def mouth_gap_m(vehicle: VehicleConfig, panel: PanelConfig, distance_m: float) -> float:
    """Gap from the foremost probe tip to the funnel mouth plane at ``distance_m`` [m]."""
    return panel.funnel_geometry.mouth_setback_m - (probe_tip_x_m(vehicle) - distance_m)


def vehicle_boxes(vehicle: VehicleConfig) -> list[Box]:
    """Bounding boxes of hulls and frame (not the probes) in the body frame."""
    out = []
    for h in vehicle.hulls:
        c = np.array(h.center_m)
        e = np.array([h.length_m / 2.0, h.radius_m, h.radius_m])
        out.append(Box(h.name, c - e, c + e))
    for f in vehicle.frame:
        c, e = np.array(f.center_m), np.array(f.half_size_m)
        out.append(Box(f.name, c - e, c + e))
    return out


def probe_boxes(vehicle: VehicleConfig) -> list[Box]:
    """Bounding boxes of the probe rods in the body frame."""
    out = []
    for pr in vehicle.probes:
        a, b = np.array(pr.base_m), np.array(pr.tip_m)
        r = pr.radius_m
        out.append(Box(pr.name, np.minimum(a, b) - r, np.maximum(a, b) + r))
    return out


def structure_boxes(panel: PanelConfig) -> tuple[list[Box], list[Box]]:
    """(solid parts, funnel bodies) of the structure as boxes in the panel frame."""
    t, s, g = panel.target, panel.structure, panel.funnel_geometry
    solid = [
        Box(
            "pedestal",
            np.array([0.0, -t.width_m / 2, -t.height_m / 2]),
            np.array([t.pedestal_depth_m, t.width_m / 2, t.height_m / 2]),
        ),
        Box(
            "back_plate",
            np.array(
                [
                    t.pedestal_depth_m,
                    -s.back_plate_half_size_yz_m[0],
                    s.back_plate_center_z_m - s.back_plate_half_size_yz_m[1],
                ]
            ),
            np.array(
                [
                    t.pedestal_depth_m + s.back_plate_thickness_m,
                    s.back_plate_half_size_yz_m[0],
                    s.back_plate_center_z_m + s.back_plate_half_size_yz_m[1],
                ]
            ),
        ),
    ]
    funnels = []
    R = g.mouth_radius_m + 2 * g.wall_thickness_m
    for f in panel.funnels:
        y, z = f.center_yz_m
        funnels.append(
            Box(
                f.name,
                np.array([g.mouth_setback_m, y - R, z - R]),
                np.array([g.mouth_setback_m + g.length_m, y + R, z + R]),
            )
        )
    return solid, funnels


def visible_fraction(vehicle: VehicleConfig, panel: PanelConfig, distance_m: float) -> float:
    """Fraction of the target's area inside the camera image at ``distance_m`` [-].

    Samples a 41 x 41 grid on the target and projects it through the configured camera.
    """
    cam = vehicle.camera
    K = camera_matrix(cam.hfov_deg, cam.width_px, cam.height_px)
    R_bc = camera_to_body_rotation(np.radians(cam.mount_rpy_deg))
    ys, zs = np.meshgrid(
        np.linspace(-panel.target.width_m / 2, panel.target.width_m / 2, 41),
        np.linspace(-panel.target.height_m / 2, panel.target.height_m / 2, 41),
    )
    pts_panel = np.column_stack([np.zeros(ys.size), ys.ravel(), zs.ravel()])
    # vehicle body frame == panel frame shifted by distance (zero relative rotation)
    pts_body = pts_panel + np.array([distance_m, 0.0, 0.0])
    pts_cam = (pts_body - np.array(cam.position_m)) @ R_bc  # R_bc.T @ p for each row
    uv, front = project_points(K, pts_cam)
    inside = front & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width_px)
    inside &= (uv[:, 1] >= 0) & (uv[:, 1] < cam.height_px)
    return float(np.mean(inside))


@dataclass(frozen=True)
class LayoutLimits:
    """Acceptance thresholds of :func:`check_layout`."""

    approach_distance_m: float
    predock_distance_m: float
    min_mouth_gap_m: float
    max_mouth_gap_m: float
    min_visible_fraction_predock: float
    clearance_m: float
    capture_factor: float = 1.25
    probe_alignment_tol_m: float = 1e-3


def check_layout(vehicle: VehicleConfig, panel: PanelConfig, limits: LayoutLimits) -> list[str]:
    """Every way the layout breaks the paper's docking procedure; empty when it is sound."""
    problems: list[str] = []
    if len(vehicle.probes) != len(panel.funnels):
        problems.append(
            f"{len(vehicle.probes)} probes but {len(panel.funnels)} funnels: they must pair up"
        )
    else:
        for pr, fu in zip(vehicle.probes, panel.funnels, strict=True):
            dy = pr.tip_m[1] - fu.center_yz_m[0]
            dz = pr.tip_m[2] - fu.center_yz_m[1]
            if math.hypot(dy, dz) > limits.probe_alignment_tol_m:
                problems.append(
                    f"{pr.name} is {math.hypot(dy, dz) * 100:.1f} cm off the axis of {fu.name}"
                )
        clearance = panel.funnel_geometry.throat_clearance_m
        if any(clearance <= 0 or pr.radius_m <= 0 for pr in vehicle.probes):
            problems.append("probe radius and throat clearance must be positive")

    full = visible_fraction(vehicle, panel, limits.approach_distance_m)
    if full < 1.0:
        problems.append(
            f"at the {limits.approach_distance_m} m approach point the camera sees only "
            f"{full * 100:.0f}% of the target (must see all of it)"
        )
    part = visible_fraction(vehicle, panel, limits.predock_distance_m)
    if part < limits.min_visible_fraction_predock:
        problems.append(
            f"at the {limits.predock_distance_m} m pre-docking point the camera sees "
            f"{part * 100:.0f}% of the target (needs >= "
            f"{limits.min_visible_fraction_predock * 100:.0f}%)"
        )
    gap = mouth_gap_m(vehicle, panel, limits.predock_distance_m)
    if not limits.min_mouth_gap_m <= gap <= limits.max_mouth_gap_m:
        problems.append(
            f"at {limits.predock_distance_m} m the probe tips are {gap * 100:.1f} cm from the funnel "
            f"mouths (must be {limits.min_mouth_gap_m * 100:.0f}-{limits.max_mouth_gap_m * 100:.0f} cm)"
        )

    solid, funnels = structure_boxes(panel)
    d_dock = docked_distance_m(vehicle, panel)
    for label, d in (("pre-docking", limits.predock_distance_m), ("docked", d_dock)):
        body = [b.shifted(-d) for b in vehicle_boxes(vehicle)]
        probes = [b.shifted(-d) for b in probe_boxes(vehicle)]
        for vb in body:
            for sb in solid + funnels:
                if vb.overlaps(sb, limits.clearance_m):
                    problems.append(
                        f"{label} ({d:.2f} m): vehicle part {vb.name} touches {sb.name}"
                    )
        for pb in probes:
            for sb in solid:
                if pb.overlaps(sb, limits.clearance_m):
                    problems.append(f"{label} ({d:.2f} m): {pb.name} touches {sb.name}")
    problems.extend(_capture_envelope_problems(vehicle, panel, limits, solid, d_dock))
    return problems


def _capture_envelope_problems(
    vehicle: VehicleConfig, panel: PanelConfig, limits: LayoutLimits, solid: list[Box], d: float
) -> list[str]:
    """Hull/frame boxes against the solid structure at the docked distance, the vehicle moved
    ``capture_factor`` x mouth radius in eight directions of the mouth plane (panel y, z).

    A hull that reaches the pedestal before the probes reach the mouths would slide along it
    and steer the probes in from outside the funnels' capture range (or jam on it).
    """
    r = limits.capture_factor * panel.funnel_geometry.mouth_radius_m
    hits: dict[tuple[str, str], list[str]] = {}
    for k in range(8):
        a = k * math.pi / 4
        dy, dz = r * math.cos(a), r * math.sin(a)
        for vb in vehicle_boxes(vehicle):
            moved = vb.shifted(-d, dy, dz)
            for sb in solid:
                if moved.overlaps(sb, limits.clearance_m):
                    hits.setdefault((vb.name, sb.name), []).append(f"{math.degrees(a):.0f}")
    return [
        f"displaced {r * 100:.1f} cm ({limits.capture_factor} x mouth radius; towards "
        f"{', '.join(dirs)} deg from panel +y to +z) the docked vehicle's {v} touches {s}: "
        "the structure, not the funnels, would decide the capture"
        for (v, s), dirs in hits.items()
    ]
