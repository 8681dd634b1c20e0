"""The designed loops meet phase margin >= 60 deg and gain margin >= 6 dB on the identified
model (checked again here with python-control from the gains, not taken from the report)."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from iauv_toolbox.control.tuning import pid_tf
from iauv_toolbox.tuning import AxisDesign, AxisModel, DesignError, DesignSpec, design_axis

PERIOD_S = 0.05


def recomputed_margins(d: AxisDesign) -> tuple[float, float, float, float]:
    """(PM_v [deg], GM_v [dB], PM_p, GM_p) from the model and the gains alone."""
    m = d.model
    G = m.plant(0.0, extra_delay_s=0.5 * PERIOD_S + d.spec.latency_s)
    Cv = pid_tf(d.velocity_gains)
    Lv = Cv * G
    # T_v = (C_v + d_lin) G / (1 + C_v G), the PI's integrator cancelled (minreal)
    Tv = ct.minreal((Cv + m.d_lin) * G / (1 + Lv), verbose=False)
    Lp = d.pose_gains.kp * Tv / ct.tf("s")
    out = []
    for L in (Lv, Lp):
        gm, pm, _, _ = ct.margin(L)
        assert np.all(np.real(ct.poles(ct.feedback(L, 1))) < 0), f"{d.axis}: unstable loop"
        out += [pm, math.inf if not np.isfinite(gm) else 20 * math.log10(gm)]
    return out[0], out[1], out[2], out[3]


@pytest.mark.parametrize("axis", ["surge", "sway", "heave", "yaw"])
def test_both_loops_meet_60deg_phase_and_6db_gain_margin_on_the_identified_model(
    designs: dict[str, AxisDesign], axis: str
) -> None:
    pm_v, gm_v, pm_p, gm_p = recomputed_margins(designs[axis])
    assert pm_v >= 60.0 - 1e-6 and gm_v >= 6.0 - 1e-6, f"velocity PM {pm_v:.1f}, GM {gm_v:.1f}"
    assert pm_p >= 60.0 - 1e-6 and gm_p >= 6.0 - 1e-6, f"pose PM {pm_p:.1f}, GM {gm_p:.1f}"
    assert designs[axis].meets()


def test_a_bandwidth_too_high_for_the_margins_is_lowered_until_they_hold(
    models: dict[str, AxisModel],
) -> None:
    d = design_axis(models["surge"], DesignSpec(velocity_bandwidth_rad_s=10.0), PERIOD_S)
    assert d.velocity.backoffs > 0
    assert d.velocity.bandwidth_rad_s < 10.0
    assert d.velocity.margins.phase_margin_deg >= 60.0
    # the crossover really is where the design put it: |L(j w_c)| = 1
    L = d.loops.velocity_open_loop
    mag = abs(complex(np.asarray(ct.evalfr(L, 1j * d.velocity.bandwidth_rad_s)).squeeze()))
    assert mag == pytest.approx(1.0, rel=1e-6)


def test_more_latency_gives_a_lower_crossover(models: dict[str, AxisModel]) -> None:
    lo = design_axis(models["surge"], DesignSpec(latency_s=0.0), PERIOD_S)
    hi = design_axis(models["surge"], DesignSpec(latency_s=0.2), PERIOD_S)
    assert hi.velocity.bandwidth_rad_s < lo.velocity.bandwidth_rad_s
    assert hi.design_delay_s == pytest.approx(lo.design_delay_s + 0.2)


def test_a_latency_no_loop_can_take_is_a_design_error(models: dict[str, AxisModel]) -> None:
    with pytest.raises(DesignError, match="surge"):
        design_axis(models["surge"], DesignSpec(latency_s=60.0, min_bandwidth_rad_s=0.5), PERIOD_S)


def test_the_feedforward_is_the_identified_damping(designs: dict[str, AxisDesign]) -> None:
    for d in designs.values():
        assert d.feedforward == (0.0, d.model.d_lin, d.model.d_quad)
