"""Record a run to an MCAP file that opens in Foxglove, read it back, and replay it.

Recording wraps the parts a :class:`~iauv_toolbox.runtime.loop.MissionRunner` holds and never
touches the loop itself: a recording vehicle (measurements out of ``advance``, commands into
``command``, every ``clock_s`` reading), a recording detector (every detection, or its absence),
a recording controller (request in, wrench out), a recording collision hook, and the runner's
``on_tick`` hook (the estimate with its covariance, the mission phase, the wrench, the frames
of the 3-D scene). :func:`record_run` does it in one call for any vehicle back end.

Log times are the measurement stamps (the vehicle's clock, in ns), never the wall clock.
Foxglove's well-known schemas (protobuf) carry what its panels show — the camera
(``foxglove.CompressedImage``, JPEG, with ``foxglove.CameraCalibration``), the detected panel
pose in the body frame and the estimated vehicle and panel poses (``foxglove.PoseInFrame``),
the frame tree (``foxglove.FrameTransforms``) and the 3-D scene (``foxglove.SceneUpdate``) —
and JSON channels carry everything else with full precision (every float is written as the
shortest decimal that reads back to the same double): the sensor readings, the detection with
its covariance, the estimate with its covariance and the filter's whole state, the phase, the
controller request, the wrench and the thruster command. The file's metadata record
``iauv.run`` holds the full validated configuration (YAML) and the rough panel fix, so
:func:`replay_recording` can rebuild the same stack.

Camera frames are stored as JPEG. The recording vehicle hands the stack the decoded JPEG, not
the raw frame, so what the detector saw is exactly what the file holds: a replay of the
recording of a simulated run with the same code and configuration reproduces the recorded
detections, estimates and commands bit for bit.

Reading (:func:`read_recording`) returns a :class:`Recording` of numpy arrays per channel, for
replay, tuning and notebooks alike.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from ..config import Config, ConfigError, config_from_dict, dump_config_yaml
from ..interfaces.controller import Request
from ..interfaces.detection import PanelDetection
from ..interfaces.measurements import (
    AhrsMeasurement,
    CameraFrame,
    DepthMeasurement,
    DvlMeasurement,
    GpsMeasurement,
    Measurement,
    ThrusterCommand,
    UsblMeasurement,
)
from ..interfaces.vehicle import VehicleHealth, VehicleInterface
from ..types import BodyWrench, FloatArray, NedPose, VehicleState
from .loop import MissionRunner, RunResult

log = logging.getLogger(__name__)

__all__ = [
    "FORMAT",
    "JPEG_QUALITY",
    "TOPICS",
    "Recording",
    "RecordingError",
    "ReplayResult",
    "ReplayVehicle",
    "RunRecording",
    "attach_recording",
    "check_record_path",
    "compare_replay",
    "decode_jpeg",
    "read_recording",
    "record_run",
    "replay_recording",
]

#: Format tag in the ``iauv.run`` metadata record; a reader refuses any other.
FORMAT = "iauv_toolbox.recording/1"
#: Default JPEG quality of recorded frames when no configuration is at hand; runs recorded by
#: ``record_run`` use ``runtime.recording_jpeg_quality``.
JPEG_QUALITY = 90

#: Topic of each recorded stream.
TOPICS = {
    "ahrs": "/sensors/ahrs",
    "dvl": "/sensors/dvl",
    "depth": "/sensors/depth",
    "gps": "/sensors/gps",
    "usbl": "/sensors/usbl",
    "camera": "/camera/frame",
    "image": "/camera/image",
    "calibration": "/camera/calibration",
    "tick": "/vehicle/tick",
    "health": "/vehicle/health",
    "collision": "/vehicle/collision",
    "command": "/vehicle/command",
    "detection": "/detection/panel",
    "detection_pose": "/detection/pose",
    "estimate": "/estimate/state",
    "estimate_pose": "/estimate/vehicle",
    "panel_pose": "/estimate/panel",
    "truth_pose": "/truth/vehicle",
    "phase": "/mission/phase",
    "phase_change": "/mission/phase_change",
    "request": "/control/request",
    "wrench": "/control/wrench",
    "tf": "/tf",
    "scene": "/scene",
}

_MEASUREMENT_KINDS: dict[type, str] = {
    AhrsMeasurement: "ahrs",
    DvlMeasurement: "dvl",
    DepthMeasurement: "depth",
    GpsMeasurement: "gps",
    UsblMeasurement: "usbl",
    CameraFrame: "camera",
}

#: Frames of the recorded frame tree. ``world`` is north-west-up (z up, as Foxglove's 3-D
#: panel expects); ``ned`` is the toolbox's world frame under it; ``camera`` is the OpenCV
#: optical frame of the camera.
FRAME_WORLD, FRAME_NED, FRAME_BODY, FRAME_CAMERA = "world", "ned", "base_link", "camera"
FRAME_PANEL, FRAME_ROUGH, FRAME_TRUTH = "panel", "panel_rough", "base_link_truth"


class RecordingError(ValueError):
    """A recording that cannot be written or read; the message is one line naming the file."""


# ---------------------------------------------------------------------------------- helpers


def _ns(stamp_s: float) -> int:
    """A stamp [s] as an MCAP log time [ns] (MCAP times are unsigned: clamped at 0)."""
    return max(0, int(round(stamp_s * 1e9)))


def _clean(x: Any) -> Any:
    """``x`` as plain JSON values: arrays as lists, non-finite floats as None."""
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, np.generic):
        return _clean(x.item())
    if is_dataclass(x) and not isinstance(x, type):
        return _clean(asdict(x))
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    return x


def _dumps(d: Mapping[str, Any]) -> bytes:
    return json.dumps(_clean(dict(d)), allow_nan=False, separators=(",", ":")).encode()


def _quat_from_rpy(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the ZYX rotation ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def _quat_from_matrix(R: FloatArray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix (Shepperd's method, stable for every rotation)."""
    m = np.asarray(R, dtype=np.float64)
    tr = float(np.trace(m))
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        return ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    i = int(np.argmax(np.diag(m)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * math.sqrt(max(1.0 + m[i, i] - m[j, j] - m[k, k], 1e-300))
    q = [0.0, 0.0, 0.0, 0.0]
    q[i] = s / 4
    q[j] = (m[j, i] + m[i, j]) / s
    q[k] = (m[k, i] + m[i, k]) / s
    q[3] = (m[k, j] - m[j, k]) / s
    return q[0], q[1], q[2], q[3]


def encode_jpeg(image_rgb: NDArray[np.uint8], quality: int = JPEG_QUALITY) -> bytes:
    """An RGB image as JPEG bytes."""
    import cv2

    ok, buf = cv2.imencode(
        ".jpg", cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality]
    )
    if not ok:
        raise RuntimeError("cv2.imencode could not encode a camera frame as JPEG")
    return bytes(buf.tobytes())


def decode_jpeg(data: bytes) -> NDArray[np.uint8]:
    """JPEG bytes as an H x W x 3 uint8 RGB image."""
    import cv2

    bgr = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError("not a decodable JPEG image")
    return np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))


def _measurement_dict(m: Measurement) -> dict[str, Any]:
    """The fields of a (non-camera) measurement, as JSON."""
    if isinstance(m, AhrsMeasurement):
        return {"stamp_s": m.stamp_s, "rpy_rad": m.rpy_rad, "rates_rad_s": m.rates_rad_s}
    if isinstance(m, DvlMeasurement):
        return {
            "stamp_s": m.stamp_s,
            "velocity_m_s": m.velocity_m_s,
            "valid": bool(m.valid),
            "mount_m": m.mount_m,
        }
    if isinstance(m, DepthMeasurement):
        return {"stamp_s": m.stamp_s, "depth_m": m.depth_m}
    if isinstance(m, GpsMeasurement):
        return {"stamp_s": m.stamp_s, "north_m": m.north_m, "east_m": m.east_m}
    if isinstance(m, UsblMeasurement):
        return {"stamp_s": m.stamp_s, "position_m": m.position_m}
    raise TypeError(f"no recording format for a {type(m).__name__}")


def _request_dict(request: Request) -> dict[str, Any]:
    d: dict[str, Any] = {"type": type(request).__name__}
    if is_dataclass(request):
        d.update(asdict(request))
    return d


def check_record_path(path: str | Path) -> Path:
    """``path`` if a new recording may be written there, else :class:`RecordingError`.

    A recording never overwrites anything: the file must not exist, and its folder must take a
    file: it is created now and probed with a file written and removed
    (:func:`~iauv_toolbox.runtime.outputs.folder_problem`; permission bits say nothing when
    running as root, and ``/proc`` refuses files to anyone). Call it before the mission runs.
    """
    from .outputs import folder_problem

    p = Path(path)
    if p.exists() or p.is_symlink():
        raise RecordingError(f"{p}: already exists (a recording never overwrites a file)")
    parent = p.parent if str(p.parent) else Path(".")
    anc = parent
    while not anc.exists():
        if anc.parent == anc:
            break
        anc = anc.parent
    if not anc.is_dir():
        raise RecordingError(f"{p}: cannot be created ({anc} is not a directory)")
    problem = folder_problem(parent)
    if problem is not None:
        raise RecordingError(f"{p}: cannot be created (its folder {parent} is {problem})")
    return p


# ---------------------------------------------------------------------------------- writer


class _Sink:
    """The MCAP file and its channels (foxglove-sdk, one context of its own per recording)."""

    def __init__(self, path: Path) -> None:
        import foxglove
        from foxglove import channels as fch
        from foxglove.mcap import MCAPWriteOptions

        self._foxglove = foxglove
        self.ctx = foxglove.Context()
        path.parent.mkdir(parents=True, exist_ok=True)
        # one thread: the recorder must not take a core from the stack it records
        opts = MCAPWriteOptions(compression_threads=0)
        self.writer = foxglove.open_mcap(
            str(path), allow_overwrite=False, context=self.ctx, writer_options=opts
        )
        self._json: dict[str, Any] = {}
        c = self.ctx
        self.image = fch.CompressedImageChannel(TOPICS["image"], context=c)
        self.calibration = fch.CameraCalibrationChannel(TOPICS["calibration"], context=c)
        self.detection_pose = fch.PoseInFrameChannel(TOPICS["detection_pose"], context=c)
        self.estimate_pose = fch.PoseInFrameChannel(TOPICS["estimate_pose"], context=c)
        self.panel_pose = fch.PoseInFrameChannel(TOPICS["panel_pose"], context=c)
        self.truth_pose = fch.PoseInFrameChannel(TOPICS["truth_pose"], context=c)
        self.tf = fch.FrameTransformsChannel(TOPICS["tf"], context=c)
        self.scene = fch.SceneUpdateChannel(TOPICS["scene"], context=c)

    def json(self, key: str, stamp_s: float, d: Mapping[str, Any]) -> None:
        """Log ``d`` on the JSON channel of ``key`` (created on first use) at ``stamp_s``."""
        ch = self._json.get(key)
        if ch is None:
            schema = self._foxglove.Schema(
                name=f"iauv.{key}",
                encoding="jsonschema",
                data=json.dumps({"title": f"iauv.{key}", "type": "object"}).encode(),
            )
            ch = self._foxglove.Channel(
                TOPICS[key], schema=schema, message_encoding="json", context=self.ctx
            )
            self._json[key] = ch
        ch.log(_dumps(d), log_time=_ns(stamp_s))

    def metadata(self, name: str, values: Mapping[str, str]) -> None:
        self.writer.write_metadata(name, dict(values))

    def close(self) -> None:
        self.writer.close()


class _Fox:
    """Builders of the Foxglove messages (imported lazily with the SDK)."""

    def __init__(self) -> None:
        from foxglove import messages as fm

        self.m = fm

    def ts(self, stamp_s: float) -> Any:
        ns = _ns(stamp_s)
        return self.m.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)

    def pose(self, position: Iterable[float], quat: tuple[float, float, float, float]) -> Any:
        x, y, z = (float(v) for v in position)
        return self.m.Pose(
            position=self.m.Vector3(x=x, y=y, z=z),
            orientation=self.m.Quaternion(x=quat[0], y=quat[1], z=quat[2], w=quat[3]),
        )

    def pose6(self, p6: FloatArray) -> Any:
        return self.pose(p6[:3], _quat_from_rpy(*(float(v) for v in p6[3:6])))

    def in_frame(self, stamp_s: float, frame: str, pose: Any) -> Any:
        return self.m.PoseInFrame(timestamp=self.ts(stamp_s), frame_id=frame, pose=pose)

    def tf(
        self,
        stamp_s: float,
        parent: str,
        child: str,
        t: Iterable[float],
        q: tuple[float, float, float, float],
    ) -> Any:
        x, y, z = (float(v) for v in t)
        return self.m.FrameTransform(
            timestamp=self.ts(stamp_s),
            parent_frame_id=parent,
            child_frame_id=child,
            translation=self.m.Vector3(x=x, y=y, z=z),
            rotation=self.m.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
        )

    def color(self, r: float, g: float, b: float, a: float) -> Any:
        return self.m.Color(r=r, g=g, b=b, a=a)


class RunRecording:
    """One run being recorded: the MCAP file and the wrappers around a runner's parts.

    Build it with :func:`attach_recording` (or let :func:`record_run` do everything). While it
    is attached, the runner's ``vehicle``, ``detector``, ``controller``, ``collision`` and
    ``on_tick`` are recording wrappers around the originals; :meth:`close` puts the originals
    back, writes the end record and finishes the file.

    Parameters
    ----------
    runner : MissionRunner
        The runner to record (not yet running).
    path : str or Path
        The new MCAP file (see :func:`check_record_path`).
    rough_panel : NedPose
        The rough panel fix the run is given (stored for the replay).
    source : str
        Which vehicle back end ran (``"sim"``, ``"mavlink"``); stored, shown by the replay.
    info : mapping, optional
        Anything else worth keeping with the run (JSON-able), e.g. the seed.
    jpeg_quality : int
        JPEG quality of the camera frames [1-100].
    """

    def __init__(
        self,
        runner: MissionRunner,
        path: str | Path,
        rough_panel: NedPose,
        *,
        source: str = "sim",
        info: Mapping[str, Any] | None = None,
        jpeg_quality: int = JPEG_QUALITY,
    ) -> None:
        if not 1 <= int(jpeg_quality) <= 100:
            raise ValueError(f"jpeg_quality must be in [1, 100], is {jpeg_quality}")
        self.path = check_record_path(path)
        self.runner = runner
        self.jpeg_quality = int(jpeg_quality)
        self.sink = _Sink(self.path)
        self.fox = _Fox()
        self.tick = 0
        """Index of the current tick: 0 before the first ``advance``, k during tick k."""
        self.seq = 0
        """Measurements recorded so far (their delivery order)."""
        self.unrecorded = 0
        """Measurements of a type the format does not know (delivered, not recorded)."""
        self.counts: dict[str, int] = {}
        self._tick_until: float | None = None
        self._tick_n = 0
        self._clock_reads: list[float] = []
        self._last_clock = math.nan
        self._phase_changes_seen = 0
        self._scene_sent = False
        self._closed = False
        self._rough = rough_panel
        self.sink.metadata(
            "iauv.run",
            {
                "format": FORMAT,
                "source": source,
                "config_yaml": dump_config_yaml(runner.cfg),
                "rough_panel": json.dumps(asdict(rough_panel)),
                "n_thrusters": str(runner.vehicle.n_thrusters),
                "info": json.dumps(_clean(dict(info or {}))),
                "toolbox_version": _version(),
            },
        )
        self._orig = (
            runner.vehicle,
            runner.detector,
            runner.controller,
            runner.collision,
            runner.on_tick,
        )
        runner.vehicle = RecordingVehicle(runner.vehicle, self)
        runner.detector = RecordingDetector(runner.detector, self)
        runner.controller = RecordingController(runner.controller, self)  # type: ignore[assignment]
        if runner.collision is not None:
            runner.collision = self._wrap_collision(runner.collision)
        orig_on_tick = runner.on_tick

        def on_tick(t: float) -> None:
            if orig_on_tick is not None:
                orig_on_tick(t)
            self._on_tick(t)

        runner.on_tick = on_tick

    # -------------------------------------------------------------- what the wrappers log
    def _count(self, key: str) -> None:
        self.counts[key] = self.counts.get(key, 0) + 1

    def _flush_tick(self) -> None:
        reads = self._clock_reads
        stamp = reads[0] if reads else (self._tick_until if self._tick_until is not None else 0.0)
        self.sink.json(
            "tick",
            stamp,
            {
                "tick": self.tick,
                "until_s": self._tick_until,
                "n": self._tick_n,
                "clock_reads_s": reads,
            },
        )
        self._count("tick")
        self._clock_reads = []

    def _begin_tick(self, until_s: float) -> None:
        self._flush_tick()
        self.tick += 1
        self._tick_until = float(until_s)
        self._tick_n = 0

    def _clock(self, t: float) -> None:
        self._clock_reads.append(float(t))
        self._last_clock = float(t)

    def _measurement(self, m: Measurement) -> Measurement:
        """Record one delivered measurement; returns what the stack is to receive."""
        kind = _MEASUREMENT_KINDS.get(type(m))
        if kind is None:
            self.unrecorded += 1
            return m
        head = {"seq": self.seq, "tick": self.tick}
        if isinstance(m, CameraFrame):
            data = encode_jpeg(m.image, self.jpeg_quality)
            seen = CameraFrame(
                m.stamp_s, decode_jpeg(data), m.K, m.R_body_camera, m.t_body_camera_m
            )
            self._frame(seen, data, head)
            out: Measurement = seen
        else:
            self.sink.json(kind, m.stamp_s, {**head, **_measurement_dict(m)})
            out = m
        self._count(kind)
        self.seq += 1
        self._tick_n += 1
        return out

    def _frame(self, m: CameraFrame, data: bytes, head: dict[str, Any]) -> None:
        f, h, w = self.fox, int(m.image.shape[0]), int(m.image.shape[1])
        self.sink.json(
            "camera",
            m.stamp_s,
            {
                **head,
                "stamp_s": m.stamp_s,
                "width": w,
                "height": h,
                "K": m.K,
                "R_body_camera": m.R_body_camera,
                "t_body_camera_m": m.t_body_camera_m,
                "jpeg_bytes": len(data),
            },
        )
        ns = _ns(m.stamp_s)
        self.sink.image.log(
            f.m.CompressedImage(
                timestamp=f.ts(m.stamp_s), frame_id=FRAME_CAMERA, data=data, format="jpeg"
            ),
            log_time=ns,
        )
        K = [float(v) for v in m.K.ravel()]
        P = [K[0], K[1], K[2], 0.0, K[3], K[4], K[5], 0.0, K[6], K[7], K[8], 0.0]
        self.sink.calibration.log(
            f.m.CameraCalibration(
                timestamp=f.ts(m.stamp_s),
                frame_id=FRAME_CAMERA,
                width=w,
                height=h,
                distortion_model="plumb_bob",
                D=[0.0] * 5,
                K=K,
                R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                P=P,
            ),
            log_time=ns,
        )
        cam = f.tf(
            m.stamp_s,
            FRAME_BODY,
            FRAME_CAMERA,
            m.t_body_camera_m,
            _quat_from_matrix(m.R_body_camera),
        )
        self.sink.tf.log(f.m.FrameTransforms(transforms=[cam]), log_time=ns)

    def _command(self, cmd: ThrusterCommand, neutral: bool) -> None:
        self.sink.json(
            "command",
            cmd.stamp_s,
            {
                "tick": self.tick,
                "stamp_s": cmd.stamp_s,
                "setpoints": cmd.setpoints,
                "neutral": neutral,
            },
        )
        self._count("command")

    def _health(self, h: VehicleHealth) -> None:
        self.sink.json("health", self._last_clock_or(0.0), {"tick": self.tick, **asdict(h)})

    def _last_clock_or(self, default: float) -> float:
        return self._last_clock if math.isfinite(self._last_clock) else default

    def _wrap_collision(self, fn: Callable[[], bool]) -> Callable[[], bool]:
        def collision() -> bool:
            hit = bool(fn())
            if hit:
                self.sink.json("collision", self._last_clock_or(0.0), {"tick": self.tick})
            return hit

        return collision

    def _detection(self, frame: CameraFrame, det: PanelDetection | None) -> None:
        d: dict[str, Any] = {"tick": self.tick, "stamp_s": frame.stamp_s, "found": det is not None}
        if det is not None:
            d.update(
                landmark_id=det.landmark_id,
                position_body_m=det.position_body_m,
                rpy_body_rad=det.rpy_body_rad,
                covariance=det.covariance,
                inliers=int(det.inliers),
                reprojection_error_px=float(det.reprojection_error_px),
            )
            f = self.fox
            self.sink.detection_pose.log(
                f.in_frame(
                    det.stamp_s,
                    FRAME_BODY,
                    f.pose6(np.concatenate([det.position_body_m, det.rpy_body_rad])),
                ),
                log_time=_ns(det.stamp_s),
            )
        self.sink.json("detection", frame.stamp_s, d)
        self._count("detection")

    def _control(self, state: VehicleState, request: Request, wrench: BodyWrench) -> None:
        self.sink.json(
            "request",
            state.stamp_s,
            {
                "tick": self.tick,
                "stamp_s": state.stamp_s,
                "request": _request_dict(request),
                "state_pose": np.concatenate([state.pose.position, state.pose.rpy]),
                "state_twist": state.twist.as_array(),
                "wrench": wrench.as_array(),
            },
        )
        self._count("request")

    def _on_tick(self, t: float) -> None:
        r = self.runner
        rec = r.recorder
        if not rec.t_s:
            return
        est, tw, panel = rec.est_pose[-1], rec.est_twist[-1], rec.est_panel[-1]
        true = rec.true_pose[-1]
        valid = bool(np.all(np.isfinite(est)))
        est_filter: dict[str, Any] | None = None
        pos_cov: FloatArray | None = None
        panel_cov: FloatArray | None = None
        ekf: Any = r.estimator
        if getattr(ekf, "initialised", False):
            x, P = ekf.state
            est_filter = {
                "time_s": float(ekf.time_s),
                "x": x,
                "P": P,
                "landmark_ids": list(ekf.landmark_ids),
            }
            pos_cov = ekf.position_covariance(t)
            lm = ekf.landmark(r.panel_id)
            if lm is not None:
                panel_cov = lm.covariance
        self.sink.json(
            "estimate",
            t,
            {
                "tick": self.tick,
                "stamp_s": t,
                "valid": valid,
                "pose": est,
                "twist": tw,
                "position_covariance_m2": pos_cov,
                "panel": panel,
                "panel_covariance": panel_cov,
                "filter": est_filter,
            },
        )
        self._count("estimate")
        phase = rec.phase[-1]
        outcome = r.mission.status.outcome
        self.sink.json(
            "phase",
            t,
            {
                "tick": self.tick,
                "stamp_s": t,
                "phase": phase,
                "outcome": None if outcome is None else outcome.value,
            },
        )
        self._count("phase")
        self._log_phase_changes()
        self.sink.json("wrench", t, {"tick": self.tick, "stamp_s": t, "wrench": rec.wrench[-1]})
        self._count("wrench")
        f, ns = self.fox, _ns(t)
        tfs = [
            f.tf(t, FRAME_WORLD, FRAME_NED, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)),
            f.tf(t, FRAME_NED, FRAME_ROUGH, self._rough.position, _quat_from_rpy(*self._rough.rpy)),
        ]
        if valid:
            tfs.append(f.tf(t, FRAME_NED, FRAME_BODY, est[:3], _quat_from_rpy(*est[3:6])))
            self.sink.estimate_pose.log(f.in_frame(t, FRAME_NED, f.pose6(est)), log_time=ns)
        if np.all(np.isfinite(panel)):
            tfs.append(f.tf(t, FRAME_NED, FRAME_PANEL, panel[:3], _quat_from_rpy(*panel[3:6])))
            self.sink.panel_pose.log(f.in_frame(t, FRAME_NED, f.pose6(panel)), log_time=ns)
        if np.all(np.isfinite(true)):
            tfs.append(f.tf(t, FRAME_NED, FRAME_TRUTH, true[:3], _quat_from_rpy(*true[3:6])))
            self.sink.truth_pose.log(f.in_frame(t, FRAME_NED, f.pose6(true)), log_time=ns)
        self.sink.tf.log(f.m.FrameTransforms(transforms=tfs), log_time=ns)
        if not self._scene_sent:
            self._scene_sent = True
            self.sink.scene.log(self._scene(t, truth=r.truth is not None), log_time=ns)

    def _log_phase_changes(self) -> None:
        changes = self.runner.mission.status.changes
        for c in changes[self._phase_changes_seen :]:
            self.sink.json(
                "phase_change",
                c.stamp_s,
                {"stamp_s": c.stamp_s, "phase": c.phase.value, "reason": c.reason},
            )
        self._phase_changes_seen = len(changes)

    def _scene(self, t: float, truth: bool) -> Any:
        """The vehicle (hulls, frame) on the estimate and the truth, the mapped panel's target
        and the rough fix, each locked to its frame."""
        f, m, cfg = self.fox, self.fox.m, self.runner.cfg
        along_x = (0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4))  # cylinder z -> x
        ident = (0.0, 0.0, 0.0, 1.0)

        def body(color: Any) -> tuple[list[Any], list[Any]]:
            cyl = [
                m.CylinderPrimitive(
                    pose=f.pose(h.center_m, along_x),
                    size=m.Vector3(x=2 * h.radius_m, y=2 * h.radius_m, z=h.length_m),
                    bottom_scale=1.0,
                    top_scale=1.0,
                    color=color,
                )
                for h in cfg.vehicle.hulls
            ]
            cubes = [
                m.CubePrimitive(
                    pose=f.pose(b.center_m, ident),
                    size=m.Vector3(
                        x=2 * b.half_size_m[0], y=2 * b.half_size_m[1], z=2 * b.half_size_m[2]
                    ),
                    color=color,
                )
                for b in cfg.vehicle.frame
            ]
            return cyl, cubes

        tg = cfg.panel.target
        arrow = m.ArrowPrimitive(
            pose=f.pose((0.0, 0.0, 0.0), ident),
            shaft_length=0.5,
            shaft_diameter=0.02,
            head_length=0.1,
            head_diameter=0.05,
            color=f.color(1.0, 0.5, 0.0, 1.0),
        )
        target = m.CubePrimitive(
            pose=f.pose((0.0, 0.0, 0.0), ident),
            size=m.Vector3(x=0.01, y=tg.width_m, z=tg.height_m),
            color=f.color(0.1, 0.4, 1.0, 0.9),
        )
        cyl, cubes = body(f.color(1.0, 0.85, 0.0, 0.9))
        ents = [
            m.SceneEntity(
                timestamp=f.ts(t),
                frame_id=FRAME_BODY,
                id="vehicle_estimate",
                frame_locked=True,
                cylinders=cyl,
                cubes=cubes,
            ),
            m.SceneEntity(
                timestamp=f.ts(t),
                frame_id=FRAME_PANEL,
                id="panel_estimate",
                frame_locked=True,
                cubes=[target],
                arrows=[arrow],
            ),
            m.SceneEntity(
                timestamp=f.ts(t),
                frame_id=FRAME_ROUGH,
                id="panel_rough_fix",
                frame_locked=True,
                arrows=[arrow],
            ),
        ]
        if truth:
            cyl_t, cubes_t = body(f.color(0.7, 0.7, 0.7, 0.35))
            ents.append(
                m.SceneEntity(
                    timestamp=f.ts(t),
                    frame_id=FRAME_TRUTH,
                    id="vehicle_truth",
                    frame_locked=True,
                    cylinders=cyl_t,
                    cubes=cubes_t,
                )
            )
        return m.SceneUpdate(entities=ents)

    # -------------------------------------------------------------- end
    def close(self) -> None:
        """Put the runner's parts back, write the end record and finish the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        r = self.runner
        try:
            self._flush_tick()
            self._log_phase_changes()
            outcome = r.mission.status.outcome
            self.sink.metadata(
                "iauv.end",
                {
                    "outcome": "" if outcome is None else outcome.value,
                    "ticks": str(self.tick),
                    "counts": json.dumps(self.counts),
                    "unrecorded_measurements": str(self.unrecorded),
                },
            )
        finally:
            (r.vehicle, r.detector, r.controller, r.collision, r.on_tick) = self._orig
            self.sink.close()

    def __enter__(self) -> RunRecording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _version() -> str:
    from .. import __version__

    return str(__version__)


class RecordingVehicle:
    """A vehicle that records what passes through it (a :class:`VehicleInterface` itself).

    Every measurement out of :meth:`advance` (camera frames as JPEG; the stack receives the
    decoded JPEG), every command and neutral into it, every clock reading and every unhealthy
    report. Anything else is the inner vehicle's.
    """

    def __init__(self, inner: VehicleInterface, rec: RunRecording) -> None:
        self.inner = inner
        self._rec = rec

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    @property
    def n_thrusters(self) -> int:
        return self.inner.n_thrusters

    def clock_s(self) -> float:
        t = self.inner.clock_s()
        self._rec._clock(t)
        return t

    def advance(self, until_s: float) -> list[Measurement]:
        self._rec._begin_tick(until_s)
        return [self._rec._measurement(m) for m in self.inner.advance(until_s)]

    def command(self, cmd: ThrusterCommand) -> None:
        self._rec._command(cmd, neutral=False)
        self.inner.command(cmd)

    def neutral(self) -> None:
        self.inner.neutral()  # first: the recording must never delay a safe stop
        try:
            t = self._rec._last_clock_or(0.0)
            self._rec._command(ThrusterCommand(t, np.zeros(self.inner.n_thrusters)), neutral=True)
        except Exception as err:  # never raises, by contract
            log.error("recording the neutral command failed: %s: %s", type(err).__name__, err)

    def health(self) -> VehicleHealth:
        h = self.inner.health()
        if not h.ok:
            self._rec._health(h)
        return h

    def diagnostics(self) -> dict[str, Any]:
        return self.inner.diagnostics()

    def close(self) -> None:
        self.inner.close()


class RecordingDetector:
    """A detector that records each of its results (a detection or None) for every frame."""

    def __init__(self, inner: Any, rec: RunRecording) -> None:
        self.inner = inner
        self._rec = rec

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def detect(self, frame: CameraFrame) -> PanelDetection | None:
        det: PanelDetection | None = self.inner.detect(frame)
        self._rec._detection(frame, det)
        return det


class RecordingController:
    """A controller that records each request, the state it was given and the wrench out."""

    def __init__(self, inner: Any, rec: RunRecording) -> None:
        self.inner = inner
        self.name: str = inner.name
        self._rec = rec

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def reset(self) -> None:
        self.inner.reset()

    def step(self, state: VehicleState, request: Request) -> BodyWrench:
        wrench: BodyWrench = self.inner.step(state, request)
        self._rec._control(state, request, wrench)
        return wrench


def attach_recording(
    runner: MissionRunner,
    path: str | Path,
    rough_panel: NedPose,
    *,
    source: str = "sim",
    info: Mapping[str, Any] | None = None,
    jpeg_quality: int = JPEG_QUALITY,
) -> RunRecording:
    """Start recording ``runner``'s next run into ``path``; see :class:`RunRecording`.

    Raises
    ------
    RecordingError
        ``path`` exists or cannot be created (checked before anything is wrapped).
    """
    return RunRecording(
        runner, path, rough_panel, source=source, info=info, jpeg_quality=jpeg_quality
    )


def record_run(
    runner: MissionRunner,
    rough_panel: NedPose,
    path: str | Path | None,
    *,
    source: str = "sim",
    info: Mapping[str, Any] | None = None,
    max_s: float | None = None,
) -> RunResult:
    """``runner.run(rough_panel, max_s)``, recorded into ``path`` (plain run when None).

    The one call a vehicle back end needs: the runner comes back with its own parts, the
    file is finished even when the run stops. ``source`` names the back end in the file.
    """
    if path is None:
        return runner.run(rough_panel, max_s)
    rec = attach_recording(
        runner,
        path,
        rough_panel,
        source=source,
        info=info,
        jpeg_quality=runner.cfg.runtime.recording_jpeg_quality,
    )
    try:
        return runner.run(rough_panel, max_s)
    finally:
        rec.close()


# ---------------------------------------------------------------------------------- reader


def _arr(rows: list[Any], width: int | None = None) -> FloatArray:
    """Rows of floats (None = NaN) as a float64 array, (n,) or (n, width)."""
    out = np.array(
        [[math.nan if v is None else v for v in r] if isinstance(r, list) else r for r in rows],
        dtype=np.float64,
    )
    if width is not None:
        out = out.reshape(len(rows), width)
    return out


def _nan_none(v: Any, n: int) -> list[float]:
    return [math.nan] * n if v is None else [math.nan if x is None else float(x) for x in v]


@dataclass
class Recording:
    """A recorded run, as numpy arrays per channel (:func:`read_recording`).

    Every table is a dict of arrays of one length. ``tick`` is the control tick a row belongs
    to (tick 0 is before the first ``advance``); ``seq`` the delivery order of a measurement.
    Missing values (no estimate yet, no panel mapped) are NaN.
    """

    path: Path
    source: str
    """Vehicle back end that ran (``sim``, ``mavlink``)."""
    config_yaml: str
    """The full validated configuration of the run (``iauv config --dump`` format)."""
    rough_panel: NedPose
    n_thrusters: int
    info: dict[str, Any]
    end: dict[str, Any]
    """``outcome``, ``ticks``, ``counts``; empty if the recording never closed."""
    ticks: dict[str, NDArray[Any]]
    """``tick``, ``until_s``, ``t_s`` (the first clock reading of the tick), ``n``."""
    clock_reads_s: list[list[float]]
    """Every clock reading of each tick, in order (index = tick)."""
    measurements: dict[str, dict[str, NDArray[Any]]]
    """Per sensor (``ahrs``, ``dvl``, ``depth``, ``gps``, ``usbl``, ``camera``): ``stamp_s``,
    ``seq``, ``tick`` and the reading's fields (``rpy_rad`` (n, 3), ``velocity_m_s``, ``valid``,
    ``mount_m``, ``depth_m``, ``north_m``, ``east_m``, ``position_m``; camera: ``K`` (n, 3, 3),
    ``R_body_camera``, ``t_body_camera_m``, ``width``, ``height``)."""
    jpeg: list[bytes]
    """The camera frames' JPEG bytes, row by row of ``measurements["camera"]``."""
    detections: dict[str, NDArray[Any]]
    """Per detector call: ``stamp_s``, ``tick``, ``found``, ``position_body_m`` (n, 3),
    ``rpy_body_rad`` (n, 3), ``covariance`` (n, 6, 6), ``inliers``, ``reprojection_error_px``."""
    estimates: dict[str, NDArray[Any]]
    """Per tick: ``stamp_s``, ``tick``, ``valid``, ``pose`` (n, 6), ``twist`` (n, 6),
    ``position_covariance_m2`` (n, 3, 3), ``panel`` (n, 6), ``panel_covariance`` (n, 6, 6)."""
    filter_states: list[dict[str, Any] | None]
    """Per tick (rows of ``estimates``): the filter's ``time_s``, ``x`` and ``P`` (arrays of
    the size the map had then) and ``landmark_ids``; None before it initialised."""
    phases: dict[str, NDArray[Any]]
    """Per tick: ``stamp_s``, ``tick``, ``phase`` (str)."""
    phase_changes: list[tuple[float, str, str]]
    """(stamp [s], phase, reason) of every transition."""
    requests: dict[str, NDArray[Any]]
    """Per controller step: ``stamp_s``, ``tick``, ``type`` (str), ``state_pose``,
    ``state_twist``, ``wrench`` (n, 6)."""
    request_fields: list[dict[str, Any]]
    """The request of each row of ``requests``, field by field."""
    wrenches: dict[str, NDArray[Any]]
    """Per tick: ``stamp_s``, ``tick``, ``wrench`` (n, 6) [N, N m]."""
    commands: dict[str, NDArray[Any]]
    """Per command sent: ``stamp_s``, ``tick``, ``setpoints`` (n, n_thrusters), ``neutral``."""
    health: list[dict[str, Any]]
    """Every unhealthy report (``tick`` and the :class:`VehicleHealth` fields)."""
    collision_ticks: NDArray[np.int64]
    """Ticks at which the collision hook reported a hull collision."""
    _delivery: list[tuple[int, str, int]] = field(default_factory=list, repr=False)
    """(tick, sensor, row) of every measurement in delivery order."""

    def config(self) -> Config:
        """The recorded configuration, validated."""
        return config_from_dict(yaml.safe_load(self.config_yaml), f"{self.path} (recorded)")

    def image(self, i: int) -> NDArray[np.uint8]:
        """Camera frame ``i`` (row of ``measurements["camera"]``) as RGB."""
        return decode_jpeg(self.jpeg[i])

    def measurement(self, sensor: str, i: int) -> Measurement:
        """Row ``i`` of ``measurements[sensor]`` as the measurement the stack received."""
        t = self.measurements[sensor]
        s = float(t["stamp_s"][i])
        if sensor == "ahrs":
            return AhrsMeasurement(s, t["rpy_rad"][i], t["rates_rad_s"][i])
        if sensor == "dvl":
            return DvlMeasurement(s, t["velocity_m_s"][i], bool(t["valid"][i]), t["mount_m"][i])
        if sensor == "depth":
            return DepthMeasurement(s, float(t["depth_m"][i]))
        if sensor == "gps":
            return GpsMeasurement(s, float(t["north_m"][i]), float(t["east_m"][i]))
        if sensor == "usbl":
            return UsblMeasurement(s, t["position_m"][i])
        if sensor == "camera":
            return CameraFrame(
                s, self.image(i), t["K"][i], t["R_body_camera"][i], t["t_body_camera_m"][i]
            )
        raise KeyError(f"no sensor {sensor!r} in a recording")

    def deliveries(self) -> list[list[tuple[str, int]]]:
        """Per tick, the (sensor, row) of each measurement ``advance`` returned, in order."""
        out: list[list[tuple[str, int]]] = [[] for _ in range(len(self.clock_reads_s))]
        for tick, sensor, row in self._delivery:
            while tick >= len(out):
                out.append([])
            out[tick].append((sensor, row))
        return out

    @property
    def duration_s(self) -> float:
        """Vehicle time from the first to the last tick [s] (0 without ticks)."""
        t = self.ticks["t_s"]
        return float(t[-1] - t[0]) if t.size else 0.0


_SENSOR_FIELDS: dict[str, dict[str, int | None]] = {
    "ahrs": {"rpy_rad": 3, "rates_rad_s": 3},
    "dvl": {"velocity_m_s": 3, "valid": None, "mount_m": 3},
    "depth": {"depth_m": None},
    "gps": {"north_m": None, "east_m": None},
    "usbl": {"position_m": 3},
    "camera": {
        "K": 9,
        "R_body_camera": 9,
        "t_body_camera_m": 3,
        "width": None,
        "height": None,
    },
}


def _table(rows: list[dict[str, Any]], fields: Mapping[str, int | None]) -> dict[str, NDArray[Any]]:
    out: dict[str, NDArray[Any]] = {}
    for k in ("stamp_s", "seq", "tick"):
        if rows and k in rows[0]:
            dt = np.float64 if k == "stamp_s" else np.int64
            out[k] = np.array([r[k] for r in rows], dtype=dt)
        elif k != "seq":
            out[k] = np.zeros(0, dtype=np.float64 if k == "stamp_s" else np.int64)
    for k, w in fields.items():
        if w is None:
            vals = [r[k] for r in rows]
            dtype = bool if vals and isinstance(vals[0], bool) else np.float64
            out[k] = np.array(vals, dtype=dtype)
        else:
            out[k] = np.array([r[k] for r in rows], dtype=np.float64).reshape(len(rows), w)
    return out


def read_recording(path: str | Path) -> Recording:
    """Read a recording written by :func:`record_run` (or :class:`RunRecording`).

    Raises
    ------
    RecordingError
        The file is missing, is not an MCAP file, is truncated or corrupt, or is not a
        recording of this toolbox; the message is one line naming the file.
    """
    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"{p}: no such recording")
    try:
        return _read(p)
    except RecordingError:
        raise
    except Exception as err:  # the file's content: whatever the parsers raise, one line
        msg = " ".join(str(err).split()) or type(err).__name__
        raise RecordingError(
            f"{p}: not a readable recording (truncated or corrupt?): {type(err).__name__}: {msg}"
        ) from None


def _read(p: Path) -> Recording:
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    json_topics = {v: k for k, v in TOPICS.items()}
    rows: dict[str, list[dict[str, Any]]] = {}
    jpeg_at: dict[int, bytes] = {}
    with p.open("rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        run = meta.get("iauv.run")
        if run is None or run.get("format") != FORMAT:
            found = "no iauv.run record" if run is None else f"format {run.get('format')!r}"
            raise RecordingError(f"{p}: not a recording of this toolbox ({found}; want {FORMAT})")
        fh.seek(0)
        reader = make_reader(fh, validate_crcs=True)
        factory = DecoderFactory()
        want = {t: k for t, k in json_topics.items() if k in _JSON_KEYS}
        decode_image: Callable[[bytes], Any] | None = None
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            topic = channel.topic
            if topic == TOPICS["image"]:
                if decode_image is None:
                    decode_image = factory.decoder_for(channel.message_encoding, schema)
                    if decode_image is None:
                        raise RecordingError(f"{p}: {topic} is not a foxglove.CompressedImage")
                jpeg_at[message.log_time] = bytes(decode_image(message.data).data)
            elif topic in want:
                rows.setdefault(want[topic], []).append(json.loads(message.data))
    end = meta.get("iauv.end", {})
    end_d: dict[str, Any] = {}
    if end:
        end_d = {
            "outcome": end.get("outcome") or None,
            "ticks": int(end.get("ticks", "0")),
            "counts": json.loads(end.get("counts", "{}")),
        }
    return _assemble(p, run, end_d, rows, jpeg_at)


_JSON_KEYS = (
    *_SENSOR_FIELDS,
    "tick",
    "health",
    "collision",
    "command",
    "detection",
    "estimate",
    "phase",
    "phase_change",
    "request",
    "wrench",
)


def _assemble(
    p: Path,
    run: dict[str, str],
    end: dict[str, Any],
    rows: dict[str, list[dict[str, Any]]],
    jpeg_at: dict[int, bytes],
) -> Recording:
    def get(key: str, order: str = "tick") -> list[dict[str, Any]]:
        rs = rows.get(key, [])
        rs.sort(key=lambda r: (r[order], r.get("seq", 0)))  # stable: write order within a tick
        return rs

    measurements: dict[str, dict[str, NDArray[Any]]] = {}
    delivery: list[tuple[int, str, int]] = []
    jpeg: list[bytes] = []
    for sensor, fields in _SENSOR_FIELDS.items():
        rs = get(sensor, "seq")
        t = _table(rs, fields)
        if sensor == "camera":
            for k in ("K", "R_body_camera"):
                t[k] = t[k].reshape(-1, 3, 3)
            t["width"] = t["width"].astype(np.int64)
            t["height"] = t["height"].astype(np.int64)
            for r in rs:
                data = jpeg_at.get(_ns(r["stamp_s"]))
                if data is None:
                    raise RecordingError(f"{p}: camera frame at {r['stamp_s']} s has no image")
                jpeg.append(data)
        measurements[sensor] = t
        delivery.extend((int(r["tick"]), sensor, i) for i, r in enumerate(rs))
    seq_of = {(s, i): int(measurements[s]["seq"][i]) for _, s, i in delivery}
    delivery.sort(key=lambda d: seq_of[(d[1], d[2])])

    trs = get("tick")
    ticks = {
        "tick": np.array([r["tick"] for r in trs], dtype=np.int64),
        "until_s": _arr([r["until_s"] for r in trs]),
        "t_s": _arr([r["clock_reads_s"][0] if r["clock_reads_s"] else None for r in trs]),
        "n": np.array([r["n"] for r in trs], dtype=np.int64),
    }
    clock_reads = [[float(v) for v in r["clock_reads_s"]] for r in trs]

    drs = get("detection")
    found = [bool(r["found"]) for r in drs]
    detections = {
        "stamp_s": _arr([r["stamp_s"] for r in drs]),
        "tick": np.array([r["tick"] for r in drs], dtype=np.int64),
        "found": np.array(found, dtype=bool),
        "position_body_m": _arr([_nan_none(r.get("position_body_m"), 3) for r in drs], 3),
        "rpy_body_rad": _arr([_nan_none(r.get("rpy_body_rad"), 3) for r in drs], 3),
        "covariance": np.array(
            [r["covariance"] if r.get("covariance") else np.full((6, 6), np.nan) for r in drs],
            dtype=np.float64,
        ).reshape(-1, 6, 6),
        "inliers": np.array([r.get("inliers", 0) for r in drs], dtype=np.int64),
        "reprojection_error_px": _arr([r.get("reprojection_error_px") for r in drs]),
    }

    ers = get("estimate")

    def mat(v: Any, n: int) -> Any:
        return np.full((n, n), np.nan) if v is None else _arr(v, n)

    estimates = {
        "stamp_s": _arr([r["stamp_s"] for r in ers]),
        "tick": np.array([r["tick"] for r in ers], dtype=np.int64),
        "valid": np.array([bool(r["valid"]) for r in ers], dtype=bool),
        "pose": _arr([_nan_none(r["pose"], 6) for r in ers], 6),
        "twist": _arr([_nan_none(r["twist"], 6) for r in ers], 6),
        "position_covariance_m2": np.array(
            [mat(r["position_covariance_m2"], 3) for r in ers], dtype=np.float64
        ).reshape(-1, 3, 3),
        "panel": _arr([_nan_none(r["panel"], 6) for r in ers], 6),
        "panel_covariance": np.array(
            [mat(r["panel_covariance"], 6) for r in ers], dtype=np.float64
        ).reshape(-1, 6, 6),
    }
    filters: list[dict[str, Any] | None] = []
    for r in ers:
        f = r.get("filter")
        if f is None:
            filters.append(None)
        else:
            x = np.array(f["x"], dtype=np.float64)
            filters.append(
                {
                    "time_s": float(f["time_s"]),
                    "x": x,
                    "P": np.array(f["P"], dtype=np.float64).reshape(x.size, x.size),
                    "landmark_ids": list(f["landmark_ids"]),
                }
            )

    prs = get("phase")
    phases = {
        "stamp_s": _arr([r["stamp_s"] for r in prs]),
        "tick": np.array([r["tick"] for r in prs], dtype=np.int64),
        "phase": np.array([r["phase"] for r in prs], dtype=str),
    }
    changes = [
        (float(r["stamp_s"]), str(r["phase"]), str(r["reason"]))
        for r in sorted(rows.get("phase_change", []), key=lambda r: r["stamp_s"])
    ]
    qrs = get("request")
    requests = {
        "stamp_s": _arr([r["stamp_s"] for r in qrs]),
        "tick": np.array([r["tick"] for r in qrs], dtype=np.int64),
        "type": np.array([r["request"]["type"] for r in qrs], dtype=str),
        "state_pose": _arr([r["state_pose"] for r in qrs], 6),
        "state_twist": _arr([r["state_twist"] for r in qrs], 6),
        "wrench": _arr([r["wrench"] for r in qrs], 6),
    }
    wrs = get("wrench")
    wrenches = {
        "stamp_s": _arr([r["stamp_s"] for r in wrs]),
        "tick": np.array([r["tick"] for r in wrs], dtype=np.int64),
        "wrench": _arr([r["wrench"] for r in wrs], 6),
    }
    n_thr = int(run.get("n_thrusters", "0"))
    crs = get("command")
    commands = {
        "stamp_s": _arr([r["stamp_s"] for r in crs]),
        "tick": np.array([r["tick"] for r in crs], dtype=np.int64),
        "setpoints": _arr([r["setpoints"] for r in crs], n_thr),
        "neutral": np.array([bool(r["neutral"]) for r in crs], dtype=bool),
    }
    rough = NedPose(**json.loads(run["rough_panel"]))
    return Recording(
        path=p,
        source=run.get("source", "?"),
        config_yaml=run["config_yaml"],
        rough_panel=rough,
        n_thrusters=n_thr,
        info=json.loads(run.get("info", "{}")),
        end=end,
        ticks=ticks,
        clock_reads_s=clock_reads,
        measurements=measurements,
        jpeg=jpeg,
        detections=detections,
        estimates=estimates,
        filter_states=filters,
        phases=phases,
        phase_changes=changes,
        requests=requests,
        request_fields=[r["request"] for r in qrs],
        wrenches=wrenches,
        commands=commands,
        health=get("health"),
        collision_ticks=np.array([r["tick"] for r in get("collision")], dtype=np.int64),
        _delivery=delivery,
    )


# ---------------------------------------------------------------------------------- replay


class ReplayVehicle:
    """A :class:`VehicleInterface` that plays a recording back, tick by tick.

    The k-th :meth:`advance` returns the measurements the recorded run's k-th ``advance``
    returned (whatever ``until_s`` is asked for), and :meth:`clock_s` returns the recorded
    clock readings of that tick in order (the last one again when asked more often), so the
    stack sees the same times. :meth:`health` is the recorded health (ok unless the recording
    holds an unhealthy report for the tick). :meth:`command` and :meth:`neutral` act on
    nothing: they are recorded in :attr:`commands` (open loop). Past the end of the recording
    time runs on to ``until_s`` with no measurements.
    """

    def __init__(self, recording: Recording) -> None:
        self.rec = recording
        self._deliveries = recording.deliveries()
        self._health = {int(h["tick"]): h for h in recording.health}
        self._collisions = {int(k) for k in recording.collision_ticks}
        self.tick = 0
        self._reads = 0
        self._past_end_s: float | None = None
        self.commands: list[tuple[int, ThrusterCommand, bool]] = []
        """(tick, command, neutral) of every command the stack sent, in order."""

    @property
    def n_thrusters(self) -> int:
        return self.rec.n_thrusters

    def clock_s(self) -> float:
        if self._past_end_s is not None:
            return self._past_end_s
        reads = self.rec.clock_reads_s[self.tick] if self.tick < len(self.rec.clock_reads_s) else []
        i = self._reads
        self._reads += 1
        if reads:
            return reads[min(i, len(reads) - 1)]
        t = self.rec.ticks["until_s"]
        return float(t[self.tick]) if self.tick < t.size and math.isfinite(t[self.tick]) else 0.0

    def advance(self, until_s: float) -> list[Measurement]:
        self.tick += 1
        self._reads = 0
        if self.tick >= len(self._deliveries):
            self._past_end_s = max(float(until_s), self._past_end_s or -math.inf)
            return []
        return [self.rec.measurement(s, i) for s, i in self._deliveries[self.tick]]

    def command(self, cmd: ThrusterCommand) -> None:
        self.commands.append((self.tick, cmd, False))

    def neutral(self) -> None:
        t = self.clock_s() if self._past_end_s is None else self._past_end_s
        self.commands.append((self.tick, ThrusterCommand(t, np.zeros(self.n_thrusters)), True))

    def health(self) -> VehicleHealth:
        h = self._health.get(self.tick)
        if h is None:
            return VehicleHealth()
        return VehicleHealth(
            bool(h["boards_alive"]), bool(h["sensors_fresh"]), bool(h["armed"]), str(h["detail"])
        )

    def collision(self) -> bool:
        """The recorded collision hook's answer for the current tick."""
        return self.tick in self._collisions

    def diagnostics(self) -> dict[str, Any]:
        return {"replay_of": str(self.rec.path), "ticks_replayed": self.tick}

    def close(self) -> None:
        pass


@dataclass
class ReplayResult:
    """What a replay computed, tick by tick, beside the recording it replayed."""

    recording: Recording
    result: RunResult
    runner: MissionRunner
    commands: list[tuple[int, ThrusterCommand, bool]]
    """(tick, command, neutral) as the replayed stack sent them."""
    filter_states: list[tuple[int, dict[str, Any] | None]]
    """(tick, filter state or None) per replayed tick."""
    ticks: NDArray[np.int64]
    """Tick index of each row of ``result.recorder``."""


def replay_recording(
    recording: Recording,
    cfg: Config | None = None,
    *,
    prepare: Callable[[MissionRunner, ReplayVehicle], None] | None = None,
) -> ReplayResult:
    """Run a fresh stack (estimator, detector, mission, controller) on a recording, open loop.

    Parameters
    ----------
    recording : Recording
        What to replay (:func:`read_recording`).
    cfg : Config, optional
        The configuration of the fresh stack; default: the recorded one.
    prepare : callable, optional
        ``prepare(runner, vehicle)`` is called before the run (benchmarks wrap the parts).

    Returns
    -------
    ReplayResult
        Compare it with the recording with :func:`compare_replay`.
    """
    from .assembly import build_runner

    cfg = cfg if cfg is not None else recording.config()
    vehicle = ReplayVehicle(recording)
    ticks: list[int] = []
    filters: list[tuple[int, dict[str, Any] | None]] = []
    holder: dict[str, MissionRunner] = {}

    def on_tick(_t: float) -> None:
        ticks.append(vehicle.tick)
        ekf: Any = holder["runner"].estimator
        if getattr(ekf, "initialised", False):
            x, P = ekf.state
            filters.append((vehicle.tick, {"time_s": float(ekf.time_s), "x": x, "P": P}))
        else:
            filters.append((vehicle.tick, None))

    runner = build_runner(cfg, vehicle, collision=vehicle.collision, on_tick=on_tick)
    holder["runner"] = runner
    if prepare is not None:
        prepare(runner, vehicle)
    t = recording.ticks["t_s"]
    period = 1.0 / cfg.control.rate_hz
    # stop after the last recorded tick: the limit falls between the last two tick times
    max_s = float(t[-1] - recording.clock_reads_s[0][0]) - 0.5 * period if t.size else 0.0
    result = runner.run(recording.rough_panel, max_s=max(max_s, 0.0))
    return ReplayResult(
        recording=recording,
        result=result,
        runner=runner,
        commands=vehicle.commands,
        filter_states=filters,
        ticks=np.asarray(ticks, dtype=np.int64),
    )


def _diff(a: NDArray[Any], b: NDArray[Any]) -> NDArray[np.float64]:
    """Per-row max |a - b|; two NaNs agree, one NaN against a number is an infinite difference."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        return np.full(min(a.shape[0], b.shape[0]), np.inf)
    d = np.abs(a - b)
    both = np.isnan(a) & np.isnan(b)
    d = np.where(both, 0.0, np.where(np.isnan(d), np.inf, d))
    return d.reshape(d.shape[0], -1).max(axis=1) if d.ndim > 1 else d


def compare_replay(rep: ReplayResult) -> dict[str, Any]:
    """Where a replay's decisions differ from the recorded ones.

    Returns
    -------
    dict
        ``identical`` (bool: same outcome, phase sequence and times, and bit-identical
        commands and estimates at every tick); ``outcome`` (recorded, replayed); ``ticks``;
        ``phases`` (both sequences of (t [s], phase) and the first difference);
        ``commands`` (``compared``, ``max_abs_difference``, ``first_difference``: the tick,
        time and both setpoint vectors of the first command that differs, and by how much);
        ``estimates`` (``max_abs_difference`` of pose, twist, panel and the filter's x and P;
        ``first_difference_t_s``); ``detections`` (found by each).
    """
    rec, res = rep.recording, rep.result
    out: dict[str, Any] = {"recording": str(rec.path), "source": rec.source}
    rec_outcome = rec.end.get("outcome") if rec.end else None
    out["outcome"] = {"recorded": rec_outcome, "replayed": res.outcome.value}

    # phases
    def seq(changes: Iterable[tuple[float, str, str]]) -> list[tuple[float, str]]:
        return [(float(t), str(ph)) for t, ph, _ in changes]

    a, b = seq(rec.phase_changes), seq(res.recorder.phase_changes)
    first_ph = None
    for i in range(max(len(a), len(b))):
        ra = a[i] if i < len(a) else None
        rb = b[i] if i < len(b) else None
        if ra != rb:
            first_ph = {"index": i, "recorded": ra, "replayed": rb}
            break
    out["phases"] = {
        "recorded": a,
        "replayed": b,
        "same": first_ph is None,
        "first_difference": first_ph,
    }

    # commands, in the order sent
    rc = rec.commands
    n = min(rc["stamp_s"].size, len(rep.commands))
    rp_sp = (
        np.array([c.setpoints for _, c, _ in rep.commands[:n]], dtype=np.float64).reshape(n, -1)
        if n
        else np.zeros((0, rec.n_thrusters))
    )
    rp_t = np.array([c.stamp_s for _, c, _ in rep.commands[:n]], dtype=np.float64)
    d_sp = _diff(rc["setpoints"][:n], rp_sp) if n else np.zeros(0)
    d_t = np.abs(rc["stamp_s"][:n] - rp_t) if n else np.zeros(0)
    bad = np.flatnonzero((d_sp > 0.0) | (d_t > 0.0))
    first_cmd = None
    if bad.size:
        i = int(bad[0])
        first_cmd = {
            "index": i,
            "tick": int(rc["tick"][i]),
            "t_s": float(rc["stamp_s"][i]),
            "max_abs": float(d_sp[i]),
            "recorded": rc["setpoints"][i].tolist(),
            "replayed": rp_sp[i].tolist(),
        }
    elif rc["stamp_s"].size != len(rep.commands):
        first_cmd = {"index": n, "tick": None, "t_s": None, "max_abs": None, "count_differs": True}
    out["commands"] = {
        "recorded": int(rc["stamp_s"].size),
        "replayed": len(rep.commands),
        "compared": n,
        "max_abs_difference": float(d_sp.max()) if d_sp.size else 0.0,
        "first_difference": first_cmd,
    }

    # estimates, per tick
    arrs = res.recorder.arrays()
    rt = {int(k): i for i, k in enumerate(rep.ticks)}
    e = rec.estimates
    common = [(j, rt[int(k)]) for j, k in enumerate(e["tick"]) if int(k) in rt]
    ja = np.array([j for j, _ in common], dtype=np.int64)
    ia = np.array([i for _, i in common], dtype=np.int64)
    est: dict[str, Any] = {"compared": len(common)}
    first_t: float | None = None
    for key, rkey in (("pose", "est_pose"), ("twist", "est_twist"), ("panel", "est_panel")):
        d = _diff(e[key][ja], arrs[rkey][ia]) if len(common) else np.zeros(0)
        est[key] = float(d.max()) if d.size else 0.0
        nz = np.flatnonzero(d > 0.0)
        if nz.size:
            t0 = float(e["stamp_s"][ja[nz[0]]])
            first_t = t0 if first_t is None else min(first_t, t0)
    dx = dp = 0.0
    rf = dict(rep.filter_states)
    for j, _ in common:
        fa, fb = rec.filter_states[j], rf.get(int(e["tick"][j]))
        if fa is None and fb is None:
            continue
        if fa is None or fb is None or fa["x"].shape != fb["x"].shape:
            dx = dp = math.inf
            t0 = float(e["stamp_s"][j])
            first_t = t0 if first_t is None else min(first_t, t0)
            continue
        ddx = float(np.max(np.abs(fa["x"] - fb["x"])))
        ddp = float(np.max(np.abs(fa["P"] - fb["P"])))
        if (ddx > 0.0 or ddp > 0.0) and first_t is None:
            first_t = float(e["stamp_s"][j])
        dx, dp = max(dx, ddx), max(dp, ddp)
    est["filter_x"], est["filter_P"] = dx, dp
    out["estimates"] = {
        "compared": len(common),
        "max_abs_difference": {
            k: est[k] for k in ("pose", "twist", "panel", "filter_x", "filter_P")
        },
        "first_difference_t_s": first_t,
    }
    out["ticks"] = {"recorded": int(e["tick"].size), "replayed": int(rep.ticks.size)}
    rec_found = rec.detections["stamp_s"][rec.detections["found"]]
    out["detections"] = {
        "recorded": int(rec_found.size),
        "replayed": len(res.recorder.detections_t_s),
    }
    est_max = max(out["estimates"]["max_abs_difference"].values())
    out["identical"] = bool(
        rec_outcome == res.outcome.value
        and first_ph is None
        and first_cmd is None
        and est_max == 0.0
        and out["ticks"]["recorded"] == out["ticks"]["replayed"]
        and len(common) == out["ticks"]["recorded"]
    )
    return out


def replay_config(
    recording: Recording, overlay: str | Path | None = None, controller: str | None = None
) -> Config:
    """The recorded configuration with the keys of ``overlay`` (a YAML file) and the
    controller back end applied on top.

    Raises
    ------
    ConfigError
        The overlay or the result does not validate (the message names the key).
    """
    from ..config import read_yaml

    base = yaml.safe_load(recording.config_yaml)
    if not isinstance(base, dict):
        raise ConfigError(f"{recording.path}: the recorded configuration is not a mapping")
    if overlay is not None:
        base = _merge(base, read_yaml(overlay))
    if controller is not None:
        base = _merge(base, {"control": {"backend": controller}})
    source = f"{recording.path} (recorded)" + (f" + {overlay}" if overlay is not None else "")
    return config_from_dict(base, source)


def _merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out
