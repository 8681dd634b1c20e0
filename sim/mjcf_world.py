"""MJCF of the world: the tank and the docking structure (paper §3, §7).

Everything here is written in the toolbox's frames (NED for the tank, the panel frame for
the structure: x into the panel, y right, z down) and converted with :mod:`sim.frames`, the
only place where MuJoCo's z-up convention appears.

The structure is one static body ``panel`` whose origin is the target centre with the
panel's yaw. It carries

* the texture-rich target (a visual plane mapped so the image spans exactly
  ``target.width_m`` x ``target.height_m``, upright and not mirrored for a docked vehicle)
  on its pedestal,
* the back plate, legs to the tank floor and the T-valve / hot-stab mock-up panels,
* one funnel per probe, built from capsules (MuJoCo collides a mesh as its convex hull, so a
  mesh funnel would be a solid cone): ``wall_segments`` capsules lying on the cone (inner
  surface tangent to it), a ring of capsules closing the mouth rim, a back stop disc at the
  throat and a mount tube to the back plate,
* a visual of the perturbation thruster and its post.

:func:`geom_roles` names every collidable world geom's role; the contact monitor classifies
contacts with it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iauv_toolbox.config.root import Config
from iauv_toolbox.config.world import FunnelConfig, PanelConfig
from iauv_toolbox.geometry.rotations import rot_z

from .frames import frd_to_mj, matrix_to_quat, ned_to_mj, rot_ned_to_mj

FloatArray = NDArray[np.float64]

DATA_DIR = Path(__file__).resolve().parents[1] / "iauv_toolbox" / "data"

#: Roles of world geoms (values of :func:`geom_roles`).
ROLE_FUNNEL = "funnel"
ROLE_STRUCTURE = "structure"
ROLE_TANK = "tank"

#: Thickness of tank walls and floor [m] (solid boxes; planes would be infinite for collision).
_TANK_WALL_THICKNESS_M = 0.2
#: Height of the tank walls above the water surface [m].
_TANK_FREEBOARD_M = 0.5
#: Size of one wall tile and of one floor tile (texture repeat) [m].
_WALL_TILE_M = 0.5
_FLOOR_TILE_M = 1.0
#: The target plane sits this far proud of the pedestal face, so it never z-fights [m].
_TARGET_PROUD_M = 0.0005
#: Mock-up panel plates: half extents along panel y and z, and thickness [m].
_MOCKUP_HALF_YZ_M = (0.16, 0.14)
_MOCKUP_THICKNESS_M = 0.03
#: Lateral (panel y) positions of the T-valve and hot-stab mock-ups [m].
_MOCKUP_Y_M = (-0.32, 0.32)
#: Legs: half size of their square section [m].
_LEG_HALF_M = 0.04
#: Perturbation thruster duct: length [m] and wall share of the radius [-].
_THRUSTER_DUCT_LENGTH_M = 0.30
_THRUSTER_POST_RADIUS_M = 0.03


@dataclass(frozen=True)
class WorldXml:
    """Pieces of MJCF that :func:`sim.mjcf.build_model_xml` splices into the model.

    ``assets`` goes inside ``<asset>``, ``worldbody`` inside ``<worldbody>`` before the
    vehicle and ``background`` (the tank, in a static body) after it, ``visual`` inside
    ``<visual>`` and ``default`` inside the top ``<default>``. The tank comes last so that
    its large faces are drawn after what stands in front of them: the renderer's depth test
    then rejects their hidden pixels before shading them (with software OpenGL that is
    about a third of a frame; the image is the same). ``roles`` maps each
    collidable world geom's name to its role (:data:`ROLE_FUNNEL`, :data:`ROLE_STRUCTURE`,
    :data:`ROLE_TANK`); ``funnel_geoms`` maps each funnel's name to its geoms' names.
    """

    assets: str
    worldbody: str
    visual: str
    default: str
    background: str = ""
    roles: dict[str, str] = field(default_factory=dict)
    funnel_geoms: dict[str, tuple[str, ...]] = field(default_factory=dict)


def resolve_data_file(name: str | Path) -> Path:
    """An existing path, else a file name in the package's data folder.

    Raises
    ------
    FileNotFoundError
        Neither exists.
    """
    p = Path(name).expanduser()
    if p.is_file():
        return p.resolve()
    q = DATA_DIR / str(name)
    if q.is_file():
        return q
    raise FileNotFoundError(f"data file {name!s} not found (nor in {DATA_DIR})")


def _f(v: ArrayLike) -> str:
    """Numbers as an MJCF attribute string."""
    return " ".join(f"{float(x):.6g}" for x in np.atleast_1d(np.asarray(v, dtype=np.float64)))


class _Geoms:
    """Collects ``<geom>`` elements written in a toolbox (NED / FRD-like) frame."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self.roles: dict[str, str] = {}

    def _add(self, name: str, role: str | None, cls: str, attrs: str) -> None:
        self.lines.append(f"<geom name={quoteattr(name)} class={quoteattr(cls)} {attrs}/>")
        if role is not None:
            self.roles[name] = role

    def box(
        self,
        name: str,
        lo: ArrayLike,
        hi: ArrayLike,
        cls: str,
        role: str | None,
        extra: str = "",
    ) -> None:
        """Axis-aligned box between corners ``lo`` and ``hi`` of the local frame [m]."""
        lo_a, hi_a = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        c = frd_to_mj(0.5 * (lo_a + hi_a))
        half = 0.5 * np.abs(hi_a - lo_a)
        self._add(name, role, cls, f'type="box" pos="{_f(c)}" size="{_f(half)}" {extra}')

    def capsule(
        self, name: str, a: ArrayLike, b: ArrayLike, radius: float, cls: str, role: str | None
    ) -> None:
        """Capsule from point ``a`` to ``b`` [m] with ``radius`` [m]."""
        ft = np.concatenate([frd_to_mj(np.asarray(a, float)), frd_to_mj(np.asarray(b, float))])
        self._add(name, role, cls, f'type="capsule" fromto="{_f(ft)}" size="{radius:.6g}"')

    def cylinder(
        self,
        name: str,
        a: ArrayLike,
        b: ArrayLike,
        radius: float,
        cls: str,
        role: str | None,
        extra: str = "",
    ) -> None:
        """Cylinder from point ``a`` to ``b`` [m] with ``radius`` [m]."""
        ft = np.concatenate([frd_to_mj(np.asarray(a, float)), frd_to_mj(np.asarray(b, float))])
        self._add(name, role, cls, f'type="cylinder" fromto="{_f(ft)}" size="{radius:.6g}" {extra}')

    def plane(
        self,
        name: str,
        center: ArrayLike,
        x_axis: ArrayLike,
        y_axis: ArrayLike,
        half_size: tuple[float, float],
        cls: str,
        extra: str = "",
        grid_m: float = 0.01,
    ) -> None:
        """Visual plane whose local x, y axes are the given local-frame directions; ``grid_m``
        is the spacing of its rendering grid [m] (MuJoCo lights planes per grid vertex)."""
        xy = np.concatenate(
            [frd_to_mj(np.asarray(x_axis, float)), frd_to_mj(np.asarray(y_axis, float))]
        )
        self._add(
            name,
            None,
            cls,
            f'type="plane" pos="{_f(frd_to_mj(np.asarray(center, float)))}" xyaxes="{_f(xy)}" '
            f'size="{half_size[0]:.6g} {half_size[1]:.6g} {grid_m:.6g}" {extra}',
        )


# ----------------------------------------------------------------------------------------------
# funnels


def funnel_throat_radius_m(cfg: Config, index: int) -> float:
    """Inner radius of funnel ``index``'s throat: its probe's radius + clearance [m]."""
    return cfg.vehicle.probes[index].radius_m + cfg.panel.funnel_geometry.throat_clearance_m


def funnel_wall_capsules(
    panel: PanelConfig, funnel: FunnelConfig, throat_radius_m: float
) -> list[tuple[FloatArray, FloatArray]]:
    """Axis end points (mouth end, throat end) of a funnel's cone capsules, panel frame [m].

    The inner cone runs from radius ``mouth_radius_m`` at ``x = mouth_setback_m`` to
    ``throat_radius_m`` where the bore begins, ``throat_length_m`` before the back stop at
    ``x = mouth_setback_m + length_m``. Each capsule's axis is that
    cone's generator moved out along the wall's normal by the capsule radius, so the capsules'
    inner surfaces are tangent to the cone.
    """
    g = panel.funnel_geometry
    x0, x1 = g.mouth_setback_m, g.mouth_setback_m + g.length_m - g.throat_length_m
    r0, r1, t = g.mouth_radius_m, throat_radius_m, g.wall_thickness_m
    # outward unit normal of the wall line in the (x, r) half plane
    n = np.array([r0 - r1, x1 - x0]) / math.hypot(r0 - r1, x1 - x0)
    (xa, ra), (xb, rb) = np.array([x0, r0]) + t * n, np.array([x1, r1]) + t * n
    cy, cz = funnel.center_yz_m
    out = []
    for i in range(g.wall_segments):
        phi = 2.0 * math.pi * i / g.wall_segments
        d = np.array([0.0, math.cos(phi), math.sin(phi)])
        c = np.array([0.0, cy, cz])
        out.append((c + np.array([xa, 0, 0]) + ra * d, c + np.array([xb, 0, 0]) + rb * d))
    return out


def funnel_max_gap_m(panel: PanelConfig, throat_radius_m: float) -> float:
    """Largest clear gap between neighbouring wall capsules (at the mouth end) [m]."""
    g = panel.funnel_geometry
    f = FunnelConfig(name="_", center_yz_m=(0.0, 0.0))
    caps = funnel_wall_capsules(panel, f, throat_radius_m)
    (a0, _), (a1, _) = caps[0], caps[1]
    return max(0.0, float(np.linalg.norm(a1 - a0)) - 2.0 * g.wall_thickness_m)


def _funnel(geoms: _Geoms, cfg: Config, index: int) -> tuple[str, ...]:
    panel = cfg.panel
    funnel = panel.funnels[index]
    g = panel.funnel_geometry
    probe = cfg.vehicle.probes[index]
    r_throat = funnel_throat_radius_m(cfg, index)
    gap = funnel_max_gap_m(panel, r_throat)
    if gap >= 2.0 * probe.radius_m:
        raise ValueError(
            f"{funnel.name}: the gap between wall capsules at the mouth ({gap * 1000:.1f} mm) "
            f"would let {probe.name} (diameter {2000 * probe.radius_m:.1f} mm) slip through; "
            "raise panel.funnel_geometry.wall_segments or wall_thickness_m"
        )
    names: list[str] = []
    caps = funnel_wall_capsules(panel, funnel, r_throat)
    t = g.wall_thickness_m
    for i, (a, b) in enumerate(caps):
        nm = f"{funnel.name}_wall_{i:02d}"
        geoms.capsule(nm, a, b, t, "funnel", ROLE_FUNNEL)
        names.append(nm)
    # rim: capsules joining neighbouring wall capsules' mouth ends (closes the mouth edge)
    for i in range(len(caps)):
        nm = f"{funnel.name}_rim_{i:02d}"
        geoms.capsule(nm, caps[i][0], caps[(i + 1) % len(caps)][0], t, "funnel", ROLE_FUNNEL)
        names.append(nm)
    cy, cz = funnel.center_yz_m
    x_throat = g.mouth_setback_m + g.length_m
    # bore: capsules parallel to the axis at the throat radius, up to the back stop
    if g.throat_length_m > 0.0:
        rb = r_throat + t
        xb = x_throat - g.throat_length_m
        for i in range(g.wall_segments):
            phi = 2.0 * math.pi * (i + 0.5) / g.wall_segments
            d = np.array([0.0, math.cos(phi), math.sin(phi)]) * rb
            a = np.array([xb, cy, cz]) + d
            b = np.array([x_throat, cy, cz]) + d
            nm = f"{funnel.name}_bore_{i:02d}"
            geoms.capsule(nm, a, b, t, "funnel_hidden", ROLE_FUNNEL)
            names.append(nm)
    # back stop: a disc whose front face is the throat plane; the probe tip seats on it
    stop_r = r_throat + 2.0 * t
    nm = f"{funnel.name}_stop"
    geoms.cylinder(
        nm, (x_throat, cy, cz), (x_throat + 2.0 * t, cy, cz), stop_r, "funnel", ROLE_FUNNEL
    )
    names.append(nm)
    # mount tube from the back stop to the back plate
    back = panel.target.pedestal_depth_m
    if back > x_throat + 2.0 * t:
        nm = f"{funnel.name}_mount"
        geoms.cylinder(
            nm, (x_throat + 2.0 * t, cy, cz), (back, cy, cz), r_throat, "funnel", ROLE_FUNNEL
        )
        names.append(nm)
    return tuple(names)


# ----------------------------------------------------------------------------------------------
# structure


def _structure(geoms: _Geoms, cfg: Config) -> None:
    panel, tank = cfg.panel, cfg.tank
    t, s = panel.target, panel.structure
    # target: image columns along panel +y (right), rows along panel +z (down), facing -x.
    # It comes before the pedestal it covers: drawn first, the depth test rejects the hidden
    # pedestal face before it is shaded (a full frame of it when docked, ~1 ms with software
    # OpenGL; the image is the same, the target being opaque and proud of the face). It is
    # visual only, so the collidable geoms keep their order (and the physics its contacts).
    geoms.plane(
        "target",
        (-_TARGET_PROUD_M, 0.0, 0.0),
        x_axis=(0.0, 1.0, 0.0),
        y_axis=(0.0, 0.0, -1.0),
        half_size=(t.width_m / 2, t.height_m / 2),
        cls="visual",
        extra='material="target"',
    )
    # pedestal: from the target surface back to the back plate
    geoms.box(
        "pedestal",
        (0.0, -t.width_m / 2, -t.height_m / 2),
        (t.pedestal_depth_m, t.width_m / 2, t.height_m / 2),
        "structure",
        ROLE_STRUCTURE,
    )
    hy, hz = s.back_plate_half_size_yz_m
    zc = s.back_plate_center_z_m
    xb0, xb1 = t.pedestal_depth_m, t.pedestal_depth_m + s.back_plate_thickness_m
    geoms.box(
        "back_plate", (xb0, -hy, zc - hz), (xb1, hy, zc + hz), "structure_yellow", ROLE_STRUCTURE
    )
    # legs from the back plate's lower corners to the floor (behind the plate)
    z_floor = tank.size_m[2] - panel.pose.down_m
    z_bottom = zc + hz
    if s.legs_to_floor and z_floor > z_bottom:
        for side, y in (("port", -hy + _LEG_HALF_M), ("starboard", hy - _LEG_HALF_M)):
            geoms.box(
                f"leg_{side}",
                (xb1, y - _LEG_HALF_M, zc - hz),
                (xb1 + 2 * _LEG_HALF_M, y + _LEG_HALF_M, z_floor),
                "structure",
                ROLE_STRUCTURE,
            )
            geoms.box(
                f"foot_{side}",
                (xb1 - 0.25, y - 2 * _LEG_HALF_M, z_floor - 0.04),
                (xb1 + 0.35, y + 2 * _LEG_HALF_M, z_floor),
                "structure",
                ROLE_STRUCTURE,
            )
    # mock-up panels on the lower part of the plate: T valve (port) and hot stab (starboard)
    zm = s.mockup_panels_z_m
    my, mz = _MOCKUP_HALF_YZ_M
    for label, y in zip(("tvalve", "hotstab"), _MOCKUP_Y_M, strict=True):
        geoms.box(
            f"{label}_panel",
            (xb0 - _MOCKUP_THICKNESS_M, y - my, zm - mz),
            (xb0, y + my, zm + mz),
            "structure_grey",
            ROLE_STRUCTURE,
        )
    x_face = xb0 - _MOCKUP_THICKNESS_M
    y_v, y_h = _MOCKUP_Y_M
    # T valve: stem + cross bar
    geoms.cylinder(
        "tvalve_stem",
        (x_face, y_v, zm),
        (x_face - 0.08, y_v, zm),
        0.015,
        "structure_dark",
        ROLE_STRUCTURE,
    )
    geoms.capsule(
        "tvalve_handle",
        (x_face - 0.08, y_v - 0.08, zm),
        (x_face - 0.08, y_v + 0.08, zm),
        0.012,
        "structure_red",
        ROLE_STRUCTURE,
    )
    # hot stab: receptacle flange + bore
    geoms.cylinder(
        "hotstab_flange",
        (x_face, y_h, zm),
        (x_face - 0.02, y_h, zm),
        0.07,
        "structure_dark",
        ROLE_STRUCTURE,
    )
    geoms.cylinder(
        "hotstab_receptacle",
        (x_face - 0.02, y_h, zm),
        (x_face - 0.09, y_h, zm),
        0.035,
        "structure_orange",
        ROLE_STRUCTURE,
    )


def _perturbation_thruster(geoms: _Geoms, cfg: Config) -> None:
    p = cfg.sim.perturbation
    pos = np.asarray(p.position_panel_m, dtype=np.float64)
    d = np.asarray(p.direction_panel, dtype=np.float64)
    d = d / np.linalg.norm(d)
    r = 0.5 * p.nozzle_diameter_m
    # the jet leaves at ``pos`` along ``d``: the duct lies behind the nozzle
    geoms.cylinder(
        "perturbation_thruster",
        pos - _THRUSTER_DUCT_LENGTH_M * d,
        pos,
        r,
        "structure_dark",
        ROLE_STRUCTURE,
    )
    z_floor = cfg.tank.size_m[2] - cfg.panel.pose.down_m
    mid = pos - 0.5 * _THRUSTER_DUCT_LENGTH_M * d
    if z_floor > mid[2] + r:
        geoms.cylinder(
            "perturbation_thruster_post",
            (mid[0], mid[1], mid[2] + r),
            (mid[0], mid[1], z_floor),
            _THRUSTER_POST_RADIUS_M,
            "structure",
            ROLE_STRUCTURE,
        )


def _tank(geoms: _Geoms, cfg: Config) -> None:
    n, e, d = cfg.tank.size_m
    w, top = _TANK_WALL_THICKNESS_M, -_TANK_FREEBOARD_M
    geoms.box("tank_floor", (-w, -w, d), (n + w, e + w, d + w), "tank_floor", ROLE_TANK)
    geoms.box("tank_wall_north", (n, -w, top), (n + w, e + w, d), "tank_wall", ROLE_TANK)
    geoms.box("tank_wall_south", (-w, -w, top), (0.0, e + w, d), "tank_wall", ROLE_TANK)
    geoms.box("tank_wall_west", (0.0, -w, top), (n, 0.0, d), "tank_wall", ROLE_TANK)
    geoms.box("tank_wall_east", (0.0, e, top), (n, e + w, d), "tank_wall", ROLE_TANK)
    # the water surface seen from below (visual only): plane facing down
    geoms.plane(
        "water_surface",
        (n / 2, e / 2, 0.0),
        x_axis=(1.0, 0.0, 0.0),
        y_axis=(0.0, -1.0, 0.0),
        half_size=(n / 2, e / 2),
        cls="visual",
        extra='material="water_surface"',
        grid_m=cfg.sim.optics.plane_grid_m,
    )


# ----------------------------------------------------------------------------------------------
# assembly


def _assets(cfg: Config) -> str:
    tex = resolve_data_file(cfg.panel.target.template_file)
    return "\n".join(
        [
            # background: water fading from lit (top) to dark (bottom)
            '<texture name="water_sky" type="skybox" builtin="gradient" '
            'rgb1="0.10 0.42 0.48" rgb2="0.01 0.08 0.12" width="256" height="256"/>',
            f'<texture name="target" type="2d" file={quoteattr(str(tex))}/>',
            '<material name="target" texture="target" texrepeat="1 1" texuniform="false" '
            'specular="0.1" shininess="0.1" emission="0.15"/>',
            # pool tiles: pale blue-grey with grout lines (regular, unlike the target)
            '<texture name="tank_wall" type="2d" builtin="flat" mark="edge" '
            'rgb1="0.55 0.62 0.64" markrgb="0.40 0.45 0.47" width="128" height="128"/>',
            f'<material name="tank_wall" texture="tank_wall" texrepeat="{1.0 / _WALL_TILE_M:.6g} '
            f'{1.0 / _WALL_TILE_M:.6g}" texuniform="true" specular="0.05"/>',
            # concrete floor: slabs with speckle
            '<texture name="tank_floor" type="2d" builtin="checker" mark="random" random="0.05" '
            'rgb1="0.42 0.42 0.40" rgb2="0.36 0.36 0.35" markrgb="0.30 0.30 0.28" '
            'width="256" height="256"/>',
            f'<material name="tank_floor" texture="tank_floor" '
            f'texrepeat="{0.5 / _FLOOR_TILE_M:.6g} {0.5 / _FLOOR_TILE_M:.6g}" texuniform="true" '
            'specular="0.02"/>',
            '<material name="water_surface" rgba="0.55 0.80 0.85 1" emission="0.6" specular="0"/>',
            '<material name="structure" rgba="0.45 0.47 0.50 1" specular="0.2"/>',
            '<material name="structure_yellow" rgba="0.85 0.70 0.15 1" specular="0.2"/>',
            '<material name="structure_grey" rgba="0.60 0.62 0.64 1" specular="0.2"/>',
            '<material name="structure_dark" rgba="0.15 0.15 0.17 1" specular="0.3"/>',
            '<material name="structure_red" rgba="0.75 0.10 0.08 1" specular="0.3"/>',
            '<material name="structure_orange" rgba="0.90 0.45 0.10 1" specular="0.3"/>',
            '<material name="funnel" rgba="0.92 0.92 0.90 1" specular="0.3"/>',
        ]
    )


def _defaults(cfg: Config) -> str:
    mu = cfg.panel.funnel_geometry.friction
    return "\n".join(
        [
            f'<default class="funnel"><geom material="funnel" friction="{mu:.6g} 0.005 0.0001" '
            'contype="1" conaffinity="1" group="0"/></default>',
            # inside the cone, never seen: collision only (group 3 is not rendered), saves
            # render time
            f'<default class="funnel_hidden"><geom material="funnel" friction="{mu:.6g} 0.005 '
            '0.0001" contype="1" conaffinity="1" group="3"/></default>',
            '<default class="structure"><geom material="structure" contype="1" conaffinity="1" '
            'group="0"/></default>',
            '<default class="structure_yellow"><geom material="structure_yellow" contype="1" '
            'conaffinity="1" group="0"/></default>',
            '<default class="structure_grey"><geom material="structure_grey" contype="1" '
            'conaffinity="1" group="0"/></default>',
            '<default class="structure_dark"><geom material="structure_dark" contype="1" '
            'conaffinity="1" group="0"/></default>',
            '<default class="structure_red"><geom material="structure_red" contype="1" '
            'conaffinity="1" group="0"/></default>',
            '<default class="structure_orange"><geom material="structure_orange" contype="1" '
            'conaffinity="1" group="0"/></default>',
            '<default class="tank_wall"><geom material="tank_wall" contype="1" conaffinity="1" '
            'group="0"/></default>',
            '<default class="tank_floor"><geom material="tank_floor" contype="1" conaffinity="1" '
            'group="0"/></default>',
            '<default class="visual"><geom contype="0" conaffinity="0" group="1"/></default>',
        ]
    )


def _visual(cfg: Config, width_px: int, height_px: int) -> str:
    o = cfg.sim.optics
    fog = o.veiling_light_rgb
    # MuJoCo's fog distances are relative to the model extent; the renderer rescales them with
    # the compiled extent. Here a nominal extent is assumed so the viewer looks right.
    return "\n".join(
        [
            f'<global offwidth="{max(width_px, 640)}" offheight="{max(height_px, 480)}"/>',
            f'<quality shadowsize="{4096 if o.shadows else 0}" numslices="{o.tessellation_slices}" '
            f'numstacks="{max(3, o.tessellation_slices // 2)}" numquads="1" '
            f'offsamples="{o.antialias_samples}"/>',
            f'<headlight ambient="{o.ambient_light:.4g} {o.ambient_light:.4g} {o.ambient_light:.4g}" '
            f'diffuse="{o.headlight:.4g} {o.headlight:.4g} {o.headlight:.4g}" specular="0.05 0.05 0.05"/>',
            f'<map fogstart="0" fogend="{o.visibility_m() / _nominal_extent(cfg):.6g}" '
            f'znear="{o.near_clip_m / _nominal_extent(cfg):.6g}" '
            f'zfar="{o.far_clip_m / _nominal_extent(cfg):.6g}"/>',
            f'<rgba fog="{_f(fog)} 1" haze="{_f(fog)} 1"/>',
        ]
    )


def _nominal_extent(cfg: Config) -> float:
    """Model extent MuJoCo will compute: half the tank's diagonal (with walls) [m]."""
    return 0.5 * float(np.linalg.norm(np.asarray(cfg.tank.size_m) + 2 * _TANK_WALL_THICKNESS_M))


def statistic_xml(cfg: Config) -> str:
    """A ``<statistic>`` element fixing MuJoCo's extent and centre to the tank's (for fog and
    clipping distances, which MuJoCo scales by the extent)."""
    c = ned_to_mj(0.5 * np.asarray(cfg.tank.size_m))
    return f'<statistic extent="{_nominal_extent(cfg):.6g}" center="{_f(c)}"/>'


def panel_body_pose_mj(cfg: Config) -> tuple[FloatArray, FloatArray]:
    """MuJoCo position and quaternion (w, x, y, z) of the static ``panel`` body."""
    p = np.array([cfg.panel.pose.north_m, cfg.panel.pose.east_m, cfg.panel.pose.down_m])
    R = rot_z(math.radians(cfg.panel.pose.yaw_deg))  # panel frame -> NED
    return ned_to_mj(p), matrix_to_quat(rot_ned_to_mj(R))


def world_xml(cfg: Config) -> WorldXml:
    """The tank, the docking structure, lights and the water look as MJCF pieces.

    Raises
    ------
    ValueError
        Probe and funnel counts differ, or a funnel's wall would let its probe slip through.
    FileNotFoundError
        The target template image is missing.
    """
    if len(cfg.vehicle.probes) != len(cfg.panel.funnels):
        raise ValueError(
            f"{len(cfg.vehicle.probes)} probes but {len(cfg.panel.funnels)} funnels: "
            "each funnel is sized for its probe"
        )
    tank = _Geoms()
    _tank(tank, cfg)
    struct = _Geoms()
    _structure(struct, cfg)
    funnel_geoms = {}
    for i, fu in enumerate(cfg.panel.funnels):
        funnel_geoms[fu.name] = _funnel(struct, cfg, i)
    _perturbation_thruster(struct, cfg)
    pos, quat = panel_body_pose_mj(cfg)
    o = cfg.sim.optics
    n, e, _ = cfg.tank.size_m
    light_pos = ned_to_mj(np.array([n / 2, e / 2, -1.0]))
    light_dir = ned_to_mj(np.array([0.0, 0.0, 1.0]))
    dl = o.overhead_light
    body = "\n".join(
        [
            f'<light name="surface_light" directional="true" pos="{_f(light_pos)}" '
            f'dir="{_f(light_dir)}" diffuse="{dl:.4g} {dl:.4g} {dl:.4g}" specular="0.1 0.1 0.1" '
            f'castshadow="{"true" if o.shadows else "false"}"/>',
            f'<body name="panel" pos="{_f(pos)}" quat="{_f(quat)}">',
            *("  " + ln for ln in struct.lines),
            "</body>",
        ]
    )
    background = "\n".join(['<body name="tank">', *("  " + ln for ln in tank.lines), "</body>"])
    cam = cfg.vehicle.camera
    roles = {**tank.roles, **struct.roles}
    return WorldXml(
        assets=_assets(cfg),
        worldbody=body,
        visual=_visual(cfg, cam.width_px, cam.height_px),
        default=_defaults(cfg),
        background=background,
        roles=roles,
        funnel_geoms=funnel_geoms,
    )


def geom_roles(cfg: Config) -> dict[str, str]:
    """Role of every collidable world geom by name (see :class:`WorldXml`)."""
    return world_xml(cfg).roles
