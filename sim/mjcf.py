"""Assemble the MuJoCo model: options, vehicle (:mod:`sim.mjcf_vehicle`) and world
(:func:`sim.mjcf_world.world_xml`: tank, docking structure, lights, water look).

Physics options: ``implicitfast`` integrator at ``cfg.sim.physics_step_s``; MuJoCo's gravity,
fluid density and viscosity are all zero, because weight, buoyancy and hydrodynamics are
applied by the simulator itself (see :mod:`sim.hydrodynamics`).
"""

from __future__ import annotations

from iauv_toolbox.config import Config

from .mjcf_vehicle import actuators_xml, vehicle_body_xml, vehicle_defaults_xml


def _world_parts(cfg: Config) -> tuple[str, str, str, str, str, str]:
    """(defaults, assets, worldbody, background, visual, statistic) strings of the world."""
    from . import mjcf_world

    w = mjcf_world.world_xml(cfg)
    return w.default, w.assets, w.worldbody, w.background, w.visual, mjcf_world.statistic_xml(cfg)


def build_model_xml(cfg: Config) -> str:
    """The complete MJCF document of vehicle and world.

    Parameters
    ----------
    cfg : Config
        The whole configuration.

    Returns
    -------
    str
        MJCF XML, loadable with ``mujoco.MjModel.from_xml_string``.
    """
    defaults, assets, worldbody, background, visual, statistic = _world_parts(cfg)
    cam = cfg.vehicle.camera
    offw, offh = max(cam.width_px, 1024), max(cam.height_px, 768)
    if "<global" not in visual:
        visual = f'<global offwidth="{offw}" offheight="{offh}"/>' + visual
    return f"""<mujoco model="iauv_{cfg.vehicle.name}">
<compiler angle="radian" autolimits="true"/>
<option timestep="{cfg.sim.physics_step_s:.9g}" integrator="implicitfast" gravity="0 0 0"
        density="0" viscosity="0"/>
{statistic}
<visual>{visual}</visual>
<default>
{vehicle_defaults_xml(cfg)}
{defaults}
</default>
<asset>{assets}</asset>
<worldbody>
{worldbody}
{vehicle_body_xml(cfg)}
{background}
</worldbody>
<actuator>
{actuators_xml(cfg)}
</actuator>
</mujoco>
"""
