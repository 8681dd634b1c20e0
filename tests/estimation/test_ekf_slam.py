"""The stateful EkfSlam: initialisation, landmarks, bad input, stale AHRS, late input, replay."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ekf_scenarios import (
    PANEL_ID,
    make_detection,
    model_measurements,
    panel_pose,
    truth_at,
    wandering_pose,
)

from iauv_toolbox.config import load_config
from iauv_toolbox.estimation import EkfSlam, Outcome
from iauv_toolbox.estimation import ekf_math as em
from iauv_toolbox.estimation.replay import AttitudeHistory
from iauv_toolbox.interfaces import (
    AhrsMeasurement,
    CameraFrame,
    DepthMeasurement,
    DvlMeasurement,
    GpsMeasurement,
    PanelDetection,
    UsblMeasurement,
)

CFG = load_config()


def corrupt(m: object, **fields: object) -> object:
    """Bypass the constructor's validation, as a broken driver or link would."""
    for k, v in fields.items():
        object.__setattr__(m, k, v)
    return m


def started(t: float = 0.0) -> EkfSlam:
    """A filter initialised by USBL at ``t`` with level attitude."""
    ekf = EkfSlam.from_config(CFG)
    ekf.process(AhrsMeasurement(t, np.zeros(3), np.zeros(3)))
    assert ekf.process(UsblMeasurement(t, np.array([8.0, 4.0, 3.0]))).outcome is Outcome.INITIALISED
    return ekf


def test_initialises_from_gps_and_recent_depth_with_zero_velocity() -> None:
    """GPS (x, y) + depth (z) initialise; velocity 0; no landmarks (exact)."""
    ekf = EkfSlam.from_config(CFG)
    assert ekf.process(DvlMeasurement(0.0, np.zeros(3))).code == "not_initialised"
    assert ekf.process(GpsMeasurement(0.1, 5.0, 3.0)).code == "no_depth"
    ekf.process(DepthMeasurement(0.2, 0.1))
    r = ekf.process(GpsMeasurement(0.3, 5.0, 3.0))
    assert r.outcome is Outcome.INITIALISED and ekf.initialised
    x, P = ekf.state
    np.testing.assert_array_equal(x, [5.0, 3.0, 0.1, 0.0, 0.0, 0.0])
    assert P[0, 0] == pytest.approx(CFG.estimation.gps_sigma_m**2)
    assert ekf.landmark_ids == []


def test_nan_and_wrong_shape_readings_are_rejected_counted_and_leave_the_state_unchanged() -> None:
    """NaN DVL, (4,) DVL, inf depth: INVALID with reason; x and P bit-identical; counted."""
    ekf = started()
    x0, P0 = ekf.state
    bad = [
        corrupt(DvlMeasurement(0.1, np.zeros(3)), velocity_m_s=np.array([0.1, np.nan, 0.0])),
        corrupt(DvlMeasurement(0.2, np.zeros(3)), velocity_m_s=np.zeros(4)),
        corrupt(DepthMeasurement(0.3, 3.0), depth_m=math.inf),
        corrupt(UsblMeasurement(0.4, np.zeros(3)), position_m=np.zeros((3, 1))),
    ]
    codes = [ekf.process(m).code for m in bad]
    assert codes == ["non_finite", "wrong_shape", "non_finite", "wrong_shape"]
    x1, P1 = ekf.state
    assert np.array_equal(x0, x1) and np.array_equal(P0, P1)
    assert ekf.stats["dvl"].invalid == 2 and ekf.stats["depth"].invalid == 1
    assert ekf.stats["usbl"].invalid == 1
    assert ekf.stats.reasons[("dvl", "non_finite")] == 1


def test_absurd_readings_are_rejected_with_a_reason() -> None:
    """Depth below the tank floor (+2 m margin), DVL at 5 m/s, GPS while 3 m deep: INVALID."""
    ekf = started()
    assert ekf.process(DepthMeasurement(0.1, 9.0)).code == "out_of_bounds"
    assert ekf.process(DvlMeasurement(0.2, np.array([5.0, 0.0, 0.0]))).code == "absurd_speed"
    ekf.process(DepthMeasurement(0.3, 3.0))
    r = ekf.process(GpsMeasurement(0.4, 8.0, 4.0))
    assert r.outcome is Outcome.INVALID and r.code == "gps_submerged"
    assert "surface" in r.reason


def test_detection_with_non_positive_definite_covariance_is_rejected() -> None:
    """A detection covariance with a negative eigenvalue is INVALID (bad_covariance)."""
    ekf = started()
    C = np.eye(6) * 1e-4
    C[0, 0] = -1e-4
    det = PanelDetection(0.1, PANEL_ID, np.array([3.0, 0, 0]), np.zeros(3), C, 100, 0.5)
    assert ekf.process_detection(det).code == "bad_covariance"
    assert ekf.landmark(PANEL_ID) is None


def test_camera_frames_are_skipped_not_counted_as_invalid() -> None:
    """A CameraFrame given to process() is SKIPPED under 'other' (the detector takes it)."""
    ekf = started()
    f = CameraFrame(0.1, np.zeros((4, 4, 3), np.uint8), np.eye(3), np.eye(3), np.zeros(3))
    assert ekf.process(f).outcome is Outcome.SKIPPED
    assert ekf.stats["other"].skipped == 1


def test_stale_ahrs_is_reported_and_blocks_attitude_dependent_updates() -> None:
    """No AHRS for 0.6 s (> 0.5 s timeout): ahrs_stale True, DVL skipped as stale_ahrs, counted."""
    ekf = started()
    assert not ekf.ahrs_stale(0.4)
    assert ekf.ahrs_stale(0.6)
    r = ekf.process(DvlMeasurement(0.6, np.zeros(3)))
    assert r.outcome is Outcome.SKIPPED and r.code == "stale_ahrs"
    assert ekf.stats.ahrs_stale_events == 1
    ekf.process(AhrsMeasurement(0.7, np.zeros(3), np.zeros(3)))
    assert not ekf.ahrs_stale(0.7)
    assert ekf.process(DvlMeasurement(0.7, np.zeros(3))).outcome is Outcome.APPLIED


def test_too_late_measurement_is_rejected_not_applied() -> None:
    """A depth reading 5 s older than the newest (window 3 s) is TOO_LATE."""
    ekf = started()
    for k in range(1, 60):
        t = 0.1 * k
        ekf.process(AhrsMeasurement(t, np.zeros(3), np.zeros(3)))
        ekf.process(DepthMeasurement(t, 3.0))
    r = ekf.process(DepthMeasurement(0.8, 3.0))
    assert r.outcome is Outcome.TOO_LATE
    assert ekf.stats["depth"].too_late == 1


def test_landmarks_are_kept_apart_by_id() -> None:
    """Two ids -> two landmarks at their own world positions (2 cm)."""
    ekf = started()
    for lid, rel in (("a", [3.0, 0.5, 0.0]), ("b", [2.0, -1.0, 0.5])):
        det = PanelDetection(0.05, lid, np.array(rel), np.zeros(3), np.eye(6) * 1e-6, 100, 0.3)
        assert ekf.process_detection(det).outcome is Outcome.LANDMARK_CREATED
    a, b = ekf.landmark("a"), ekf.landmark("b")
    assert a is not None and b is not None
    np.testing.assert_allclose(a.pose.position, [11.0, 4.5, 3.0], atol=0.02)
    np.testing.assert_allclose(b.pose.position, [10.0, 3.0, 3.5], atol=0.02)
    assert ekf.landmark_ids == ["a", "b"] and ekf.state[0].size == 18


def test_candidate_validation_adds_the_landmark_after_three_consistent_sightings() -> None:
    """confirm_sightings=3: 2 sightings -> candidate; an inconsistent one (1 m off) restarts;
    the 3rd consistent one adds it."""
    est = CFG.estimation.model_copy(
        update={"landmarks": CFG.estimation.landmarks.model_copy(update={"confirm_sightings": 3})}
    )
    ekf = EkfSlam(est, CFG.vehicle, CFG.tank)
    ekf.process(AhrsMeasurement(0.0, np.zeros(3), np.zeros(3)))
    ekf.process(UsblMeasurement(0.0, np.array([8.0, 4.0, 3.0])))

    def see(t: float, x_m: float) -> Outcome:
        det = PanelDetection(
            t, PANEL_ID, np.array([x_m, 0, 0]), np.zeros(3), np.eye(6) * 1e-4, 80, 1
        )
        return ekf.process_detection(det).outcome

    assert see(0.1, 3.0) is Outcome.CANDIDATE
    assert see(0.2, 4.0) is Outcome.CANDIDATE  # 1 m off: restarts the count
    assert see(0.3, 3.0) is Outcome.CANDIDATE  # inconsistent with 4.0: restarts again
    assert see(0.4, 3.0) is Outcome.CANDIDATE
    assert ekf.landmark(PANEL_ID) is None
    assert see(0.5, 3.0) is Outcome.LANDMARK_CREATED
    assert ekf.stats.reasons[("landmark", "candidate_inconsistent")] == 2


def test_outlier_detection_of_1m_is_gated_while_tracking() -> None:
    """While the panel is tracked, a detection 1 m off is GATED (d2 > 25) and leaves x unchanged."""
    cfg = CFG
    rng = np.random.default_rng(0)
    panel_p, panel_rpy = panel_pose(cfg)
    ekf = EkfSlam.from_config(cfg)
    ekf.process(UsblMeasurement(0.0, truth_at(0.0, wandering_pose).p))
    for k in range(100):
        t = 0.1 * k
        tr = truth_at(t, wandering_pose)
        ekf.process(AhrsMeasurement(t, tr.rpy, tr.nu[3:]))
        ekf.process(DvlMeasurement(t, tr.nu[:3] + np.cross(tr.nu[3:], cfg.vehicle.dvl_position_m)))
        ekf.process_detection(make_detection(rng, tr, panel_p, panel_rpy))
    tr = truth_at(10.0, wandering_pose)
    ekf.process(AhrsMeasurement(10.0, tr.rpy, tr.nu[3:]))
    r = ekf.process_detection(
        make_detection(rng, tr, panel_p, panel_rpy, offset_m=np.array([0.0, 1.0, 0.0]))
    )
    assert r.outcome is Outcome.GATED and r.nis is not None and r.nis > 25.0
    assert ekf.stats["landmark"].gated == 1


def _run(items: list[object], cfg=CFG) -> EkfSlam:
    ekf = EkfSlam.from_config(cfg)
    for m in items:
        ekf.process(m)
    return ekf


def test_late_detections_replayed_at_their_stamp_equal_on_time_processing_to_1e_9() -> None:
    """Detections delivered 0.1 s late (after newer DVL/depth/AHRS) give the same final state as
    feeding everything in stamp order: |dx| < 1e-9, |dP| < 1e-12."""
    rng = np.random.default_rng(4)
    data, _ = model_measurements(rng, CFG, 20.0, latency_s=0.1)
    late = _run([d.item for d in data])
    by_stamp = sorted((d.item for d in data), key=lambda m: m.stamp_s)  # type: ignore[attr-defined]
    on_time = _run(by_stamp)
    assert late.stats["landmark"].replayed > 30
    xa, Pa = late.state
    xb, Pb = on_time.state
    np.testing.assert_allclose(xa, xb, atol=1e-9)
    np.testing.assert_allclose(Pa, Pb, atol=1e-12)
    assert late.stats["landmark"].applied == on_time.stats["landmark"].applied


def test_functional_and_class_forms_agree_over_a_20s_run_to_1e_9() -> None:
    """EkfSlam (replaying 0.1 s-late detections) equals a loop of the pure ekf_math functions over
    the same readings in stamp order (state 1e-9, covariance 1e-12)."""
    cfg = CFG
    est = cfg.estimation
    rng = np.random.default_rng(8)
    data, _ = model_measurements(rng, cfg, 20.0, latency_s=0.1)
    ekf = _run([d.item for d in data])

    att = AttitudeHistory(keep_s=1e9, max_gap_s=est.ahrs_timeout_s)
    items = sorted((d.item for d in data), key=lambda m: m.stamp_s)  # type: ignore[attr-defined]
    for m in items:
        if isinstance(m, AhrsMeasurement):
            att.add(m.stamp_s, m.rpy_rad, m.rates_rad_s)
    q = np.array(est.acceleration_noise_psd)
    qp = np.array(est.position_noise_psd)
    Sa = np.diag(np.square(est.ahrs_attitude_sigma_rad))
    x = P = None
    t = 0.0
    for m in items:
        if isinstance(m, AhrsMeasurement):
            continue
        if x is None:
            assert isinstance(m, UsblMeasurement)
            rng_m = np.linalg.norm(m.position_m - np.array(est.usbl_transceiver_ned_m))
            var = est.usbl_sigma_m**2 + (est.usbl_range_fraction * rng_m) ** 2
            x = np.concatenate((m.position_m, np.zeros(3)))
            P = np.diag([var] * 3 + [est.initial_velocity_sigma_m_s**2] * 3)
            t = m.stamp_s
            continue
        a = att.at(m.stamp_s)
        x, P = em.predict(x, P, a.R, m.stamp_s - t, q, qp)
        t = m.stamp_s
        if isinstance(m, DepthMeasurement):
            cols, Hc = em.position_model("depth")
            R = np.array([[est.depth_sigma_m**2]])
            y = np.array([m.depth_m]) - x[cols]
        elif isinstance(m, DvlMeasurement):
            z, R = em.dvl_measurement(
                m.velocity_m_s, a.rates, m.mount_m, est.dvl_sigma_m_s, est.ahrs_rate_sigma_rad_s
            )
            cols, Hc, y = em.DVL_COLS, np.eye(3), z - x[3:6]
        else:
            assert isinstance(m, PanelDetection)
            if x.size == 6:
                l, G, N, _ = em.landmark_from_detection(
                    x, a.R, a.rpy, m.position_body_m, m.rpy_body_rad, m.covariance, Sa
                )
                x, P = em.augment(x, P, l, G, N)
                continue
            ob = em.landmark_observation(
                x, 0, a.R, a.rpy, m.position_body_m, m.rpy_body_rad, m.covariance, Sa
            )
            cols, Hc, R, y = ob.cols, ob.Hc, ob.R, ob.y
        inn = em.innovation(P, y, cols, Hc, R)
        gate = {1: est.gates.depth, 3: est.gates.dvl, 6: est.gates.landmark}[y.size]
        if inn.d2 <= gate:
            x, P, _ = em.joseph_update(x, P, inn, cols, Hc, R)
            em.wrap_landmark_angles(x)
    xa, Pa = ekf.state
    np.testing.assert_allclose(xa, x, atol=1e-9)
    np.testing.assert_allclose(Pa, P, atol=1e-12)
    assert np.array_equal(Pa, Pa.T) and np.min(np.linalg.eigvalsh(Pa)) > 0.0


def test_out_of_order_navigation_readings_are_replayed_to_the_in_order_result_to_1e_9() -> None:
    """Swapping neighbouring DVL and depth readings (0.05-0.3 s late) changes nothing (1e-9)."""
    rng = np.random.default_rng(6)
    data, _ = model_measurements(rng, CFG, 10.0, detections=False)
    items = [d.item for d in data]
    shuffled = list(items)
    nav = [i for i, m in enumerate(items) if isinstance(m, DvlMeasurement | DepthMeasurement)]
    for k in range(2, len(nav) - 3, 4):  # deliver a reading after the next two or three
        i, j = nav[k], nav[k + 2 + k % 2]
        shuffled[i], shuffled[j] = shuffled[j], shuffled[i]
    a, b = _run(items), _run(shuffled)
    assert b.stats["dvl"].replayed + b.stats["depth"].replayed > 10
    np.testing.assert_allclose(a.state[0], b.state[0], atol=1e-9)
    np.testing.assert_allclose(a.state[1], b.state[1], atol=1e-12)


def test_vehicle_state_uses_ahrs_attitude_and_rates_and_predicts_forward() -> None:
    """vehicle_state(at_s): attitude/rates from the AHRS (exact), position advanced by R v dt."""
    ekf = started()
    rpy = np.array([0.01, -0.02, 0.5])
    ekf.process(AhrsMeasurement(0.1, rpy, np.array([0.0, 0.0, 0.1])))
    ekf.process(
        DvlMeasurement(
            0.1, np.array([0.3, 0.0, 0.0]) + np.cross([0, 0, 0.1], CFG.vehicle.dvl_position_m)
        )
    )
    st0 = ekf.vehicle_state()
    st = ekf.vehicle_state(at_s=1.1)
    np.testing.assert_allclose(st.pose.rpy, rpy)
    assert st.twist.r_rad_s == pytest.approx(0.1)
    u = st0.twist.u_m_s
    assert 0.0 < u <= 0.3
    np.testing.assert_allclose(
        st.pose.position - st0.pose.position,
        em.rpy_to_matrix(*rpy) @ np.array([u, st0.twist.v_m_s, st0.twist.w_m_s]),
        atol=1e-12,
    )
    assert np.all(np.diag(ekf.position_covariance(at_s=1.1)) > np.diag(ekf.position_covariance()))


def test_gps_fixes_at_the_surface_update_x_y_only() -> None:
    """At the surface a GPS fix shrinks the x, y variances and leaves z's unchanged (1e-12)."""
    ekf = EkfSlam.from_config(CFG)
    ekf.process(AhrsMeasurement(0.0, np.zeros(3), np.zeros(3)))
    ekf.process(DepthMeasurement(0.0, 0.1))
    ekf.process(GpsMeasurement(0.0, 5.0, 3.0))
    P0 = ekf.state[1]
    r = ekf.process(GpsMeasurement(0.0, 5.2, 2.9))
    assert r.outcome is Outcome.APPLIED
    P1 = ekf.state[1]
    assert P1[0, 0] < 0.6 * P0[0, 0] and P1[1, 1] < 0.6 * P0[1, 1]
    assert P1[2, 2] == pytest.approx(P0[2, 2], abs=1e-12)


def test_dvl_reading_half_a_metre_per_second_off_is_gated_by_the_velocity_gate() -> None:
    """After 2 s of consistent DVL at rest, a 0.5 m/s jump is GATED (d2 > 16) and counted."""
    ekf = started()
    for k in range(1, 11):
        t = 0.2 * k
        ekf.process(AhrsMeasurement(t, np.zeros(3), np.zeros(3)))
        assert ekf.process(DvlMeasurement(t, np.zeros(3))).outcome is Outcome.APPLIED
    ekf.process(AhrsMeasurement(2.2, np.zeros(3), np.zeros(3)))
    r = ekf.process(DvlMeasurement(2.2, np.array([0.5, 0.0, 0.0])))
    assert r.outcome is Outcome.GATED and r.nis is not None and r.nis > 16.0
    assert ekf.stats["dvl"].gated == 1 and ekf.stats.reasons[("dvl", "gate")] == 1


def test_dvl_without_bottom_lock_is_skipped_with_its_reason() -> None:
    """valid=False (no bottom lock) never reaches the state: SKIPPED, code no_bottom_lock."""
    ekf = started()
    ekf.process(AhrsMeasurement(0.1, np.zeros(3), np.zeros(3)))
    x0 = ekf.state[0]
    r = ekf.process(DvlMeasurement(0.1, np.zeros(3), valid=False))
    assert r.outcome is Outcome.SKIPPED and r.code == "no_bottom_lock"
    np.testing.assert_array_equal(ekf.state[0], x0)
