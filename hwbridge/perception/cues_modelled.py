"""Modelled-mode cues: leg, torso and sound detections drawn from the sim's ground truth.

:class:`ModelledCues` is the ``"modelled"`` :class:`~hwbridge.perception.cues.CueSource`
(sim only). Instead of running IAV, HOG and MUSIC on rendered sensor data it reads the
world's ground truth (people's poses and heights, active sound emitters, the robot's true
pose) and draws detections with the probabilities and noise of a :class:`CueModel`
calibrated on the rendered mode (``hwbridge calibrate p2-cues``; the shipped
``models/p2_cues.json`` and its report say what was measured):

* **legs** at ``leg_rate_hz``: each leg of each person (its axis at the laser's height)
  inside the laser's field of view and in line of sight is detected with the measured
  per-leg probability at its range, at the true range and bearing plus normal noise of the
  measured standard deviations; plus Poisson false positives at the rate measured in a
  cluttered room;
* **torsos** at ``torso_rate_hz``: a person inside the camera's horizontal field of view is
  detected with the measured HOG rate at its range and body yaw (interpolated bilinearly;
  yaw folded to 0-90 deg, a back view counted as a front view), times the fraction of three
  line-of-sight rays (head, chest, hips) that reach the person (two of three needed). The
  detection's box has the height HOG's boxes had (the pinhole height of the HOG window times
  the measured ratio and spread) and the measured column noise, and goes through the same
  box → (range, bearing) conversion as the rendered mode (:meth:`TorsoDetector.locate`, the
  sim Kinect's range fit :data:`~hwbridge.perception.torso.SIM_KINECT_RANGE_FIT`). Frames
  where HOG boxed only part of the body (close up, where the camera cuts it; side-on) are
  drawn too, at the measured rate, with the measured (smaller) box size, so their range
  comes out too long as in the rendered mode;
* **sound** at ``sound_rate_hz``: the active emitter with the highest SNR at the array
  (level at 1 m, 1/r spreading, over ``ambient_noise_db_spl``) is detected with the
  measured MUSIC rate at that SNR, with the measured bearing noise and median power; a
  talker behind the Kinect's linear array (more than 90 deg off its normal) is reported at
  her true azimuth with the measured ``p_report_back`` and at her front mirror image
  otherwise (the calibration measures 0 for the sim's MUSIC, which searches the front
  half-plane only: always the mirror; a HARK with transfer functions all round would be
  nearer 0.5); the mirror is left to the perception (:mod:`hwbridge.perception.sound`);
  without a detection a noise-only false positive appears at the measured rate. The frame
  goes through a :class:`SoundObserver` (threshold, loudest, latch with the robot's
  odometry) exactly as the rendered mode's localiser frames do, so ``Cues.sounds`` holds
  latched bearings in both modes.

Line of sight is a ray test (:func:`hwbridge.sim.laser.cast_rays`, the robot's own body
excluded) on the world's client; pass ``call`` (e.g. :meth:`WorldThread.call`) when another
thread steps the world, so the rays run on that thread.

All randomness comes from one generator (``seed``, or the world's next spawned stream), so
the same seed, world and call sequence give the same detections.

Not modelled: correlation of misses over time (each sample is drawn independently, where
a real detector misses the same pose frame after frame), partial-occlusion box shapes,
the torso's false positives' dependence on the scene, reverberation, more than one sound
source per frame.
"""

from __future__ import annotations

import bisect
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Literal, TypeVar

import numpy as np
import numpy.typing as npt

from hwbridge.errors import ConfigError, InvalidCommand
from hwbridge.perception.cues import Cues
from hwbridge.perception.geometry import sensor_to_robot
from hwbridge.perception.legs import LegDetection
from hwbridge.perception.sound import SoundBearing, SoundObserver, SoundParams
from hwbridge.perception.torso import (
    SIM_KINECT_RANGE_FIT,
    BoundingBox,
    TorsoDetection,
    TorsoDetector,
    TorsoParams,
)
from hwbridge.robot import Robot
from hwbridge.types import Pose2D, SoundSource, SoundSources, wrap_angle

__all__ = [
    "DEFAULT_MODEL_PATH",
    "CueModel",
    "ModelledCueParams",
    "ModelledCues",
    "fold_yaw_deg",
]

T = TypeVar("T")
FloatArray = npt.NDArray[np.float64]

#: The shipped model (``hwbridge calibrate p2-cues`` writes it).
DEFAULT_MODEL_PATH = Path(__file__).resolve().parent / "models" / "p2_cues.json"


def fold_yaw_deg(rel_rad: float) -> float:
    """Body yaw relative to facing the camera, folded to [0, 90] deg (back = front)."""
    a = abs(math.degrees(wrap_angle(rel_rad)))
    return 180.0 - a if a > 90.0 else a


def _interp(x: float, xs: Sequence[float], ys: Sequence[float]) -> float:
    """``float(np.interp(x, xs, ys))`` for one float ``x``, bit for bit (numpy's branches and
    arithmetic), in plain Python: a scalar ``np.interp`` costs about 10 µs of call overhead,
    and the draws make thousands a minute. ``xs`` increasing, as for ``np.interp``."""
    if x != x:  # NaN
        return x
    last = len(xs) - 1
    if x < xs[0]:
        return float(ys[0])
    if x > xs[last]:
        return float(ys[last])
    j = bisect.bisect_right(xs, x) - 1
    if j == last or xs[j] == x:
        return float(ys[j])
    slope = (ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j])
    out = slope * (x - xs[j]) + ys[j]
    if out != out:  # numpy's fall-backs for a non-finite slope
        out = slope * (x - xs[j + 1]) + ys[j + 1]
        if out != out and ys[j] == ys[j + 1]:
            out = ys[j]
    return float(out)


@dataclass(frozen=True)
class CueModel:
    """Detection probabilities and noise of the three detectors (from the model JSON).

    Tables are interpolated linearly and held at their end values outside their range.
    """

    torso_ranges_m: FloatArray
    torso_yaws_deg: FloatArray
    torso_p: FloatArray  # (ranges, yaws)
    torso_p_partial: FloatArray  # (ranges, yaws), frames with only a partial box
    torso_partial_ratio: float
    torso_partial_log_std: float
    torso_fp_per_frame: float
    torso_box_ratio: float
    torso_box_log_std: float
    torso_centre_std_px: float
    leg_ranges_m: FloatArray
    leg_p: FloatArray
    leg_range_std_m: FloatArray
    leg_bearing_std_rad: FloatArray
    leg_fp_per_scan: float
    sound_snr_db: FloatArray
    sound_p: FloatArray
    sound_bearing_std_rad: FloatArray
    sound_power_db: FloatArray
    sound_fp_per_window: float
    sound_p_report_back: float = 0.0
    raw: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)
    _lists: dict[str, list[float]] = field(init=False, compare=False, repr=False)
    _rows: dict[str, list[list[float]]] = field(init=False, compare=False, repr=False)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CueModel:
        """Build from the JSON structure ``hwbridge calibrate p2-cues`` writes."""
        try:
            t, lg, s = d["torso"], d["legs"], d["sound"]

            def arr(x: Any) -> FloatArray:
                return np.asarray(x, dtype=np.float64)

            m = cls(
                torso_ranges_m=arr(t["ranges_m"]),
                torso_yaws_deg=arr(t["yaws_deg"]),
                torso_p=arr(t["p_detect"]),
                torso_p_partial=arr(t["p_partial"]),
                torso_partial_ratio=float(t["partial_height_ratio"]),
                torso_partial_log_std=float(t["partial_height_log_std"]),
                torso_fp_per_frame=float(t["false_positives_per_frame"]),
                torso_box_ratio=float(t["box_height_ratio_mean"]),
                torso_box_log_std=float(t["box_height_log_std"]),
                torso_centre_std_px=float(t["centre_std_px"]),
                leg_ranges_m=arr(lg["ranges_m"]),
                leg_p=arr(lg["p_detect_leg"]),
                leg_range_std_m=arr(lg["range_std_m"]),
                leg_bearing_std_rad=arr(lg["bearing_std_rad"]),
                leg_fp_per_scan=float(lg["false_positives_per_scan"]),
                sound_snr_db=arr(s["snr_db"]),
                sound_p=arr(s["p_detect"]),
                sound_bearing_std_rad=arr(s["bearing_std_rad"]),
                sound_power_db=arr(s["power_db"]),
                sound_fp_per_window=float(s["false_positives_per_window"]),
                sound_p_report_back=float(s.get("behind", {}).get("p_report_back", 0.0)),
                raw=d,
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"not a p2 cue model: {exc!r}") from exc
        if not 0.0 <= m.sound_p_report_back <= 1.0:
            raise ConfigError(f"sound p_report_back {m.sound_p_report_back} is not in [0, 1]")
        shape = (len(m.torso_ranges_m), len(m.torso_yaws_deg))
        if m.torso_p.shape != shape or m.torso_p_partial.shape != shape:
            raise ConfigError("torso p_detect / p_partial tables do not match ranges x yaws")
        return m

    @classmethod
    def load(cls, path: str | Path | None = None) -> CueModel:
        """Read a model JSON (default: the shipped one)."""
        p = Path(path) if path is not None else DEFAULT_MODEL_PATH
        try:
            data = json.loads(p.read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError(f"cannot read the cue model {p}: {exc}") from exc
        return cls.from_dict(data)

    def p_torso(self, range_m: float, yaw_deg: float) -> float:
        """HOG true-positive probability per frame at this range and folded yaw."""
        return self._table("torso_p", range_m, yaw_deg)

    def p_torso_partial(self, range_m: float, yaw_deg: float) -> float:
        """Probability of a frame with only a partial box on the person (no true positive)."""
        return self._table("torso_p_partial", range_m, yaw_deg)

    def _table(self, table: str, range_m: float, yaw_deg: float) -> float:
        yaws = self._lists["torso_yaws_deg"]
        rows = [_interp(yaw_deg, yaws, row) for row in self._rows[table]]
        return _interp(range_m, self._lists["torso_ranges_m"], rows)

    def p_leg(self, range_m: float) -> float:
        """Probability that IAV detects one leg at this range in one scan."""
        return self.interp(range_m, "leg_ranges_m", "leg_p")

    def p_sound(self, snr_db: float) -> float:
        """Probability that MUSIC reports the talker (within 30 deg) in one window."""
        return self.interp(snr_db, "sound_snr_db", "sound_p")

    def interp(self, x: float, xs: str, ys: str) -> float:
        """``np.interp(x, self.<xs>, self.<ys>)`` of two of the model's 1-D tables, by field
        name (see :func:`_interp`)."""
        return _interp(x, self._lists[xs], self._lists[ys])

    def __post_init__(self) -> None:
        # the tables as Python lists for _interp (the arrays are never mutated)
        lists: dict[str, list[float]] = {}
        rows: dict[str, list[list[float]]] = {}
        for f in fields(self):
            if not f.init:
                continue
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray) and v.ndim == 1:
                lists[f.name] = [float(x) for x in v]
            elif isinstance(v, np.ndarray) and v.ndim == 2:
                rows[f.name] = [[float(x) for x in row] for row in v]
        object.__setattr__(self, "_lists", lists)
        object.__setattr__(self, "_rows", rows)


@dataclass(frozen=True)
class ModelledCueParams:
    """Sensor set-up of :class:`ModelledCues` (defaults: the sim Husky's).

    Attributes:
        laser_mount, camera_mount, mic_mount: sensor poses in the robot frame.
        laser_height_m, camera_height_m: heights above the floor (sim Husky: 0.466, 1.0).
        laser_fov_rad, laser_max_range_m: the SICK's field of view and range.
        camera_hfov_rad, camera_width_px, camera_height_px: the Kinect colour camera.
        leg_rate_hz, torso_rate_hz, sound_rate_hz: detector rates (seed 10 Hz legs, 5 Hz
            HOG; the sim array localises at 4 Hz).
        ambient_noise_db_spl: the ambient level the SNR is computed against (the sim
            array's default 40 dB SPL).
        false_positives: draw the measured false positives (``False``: only true people).
        torso: the box → range conversion (its ``sensor_mount`` is replaced by
            ``camera_mount``); default the sim Kinect's linear range fit.
        sound: the sound observer the drawn localisation frames go through, as in the
            rendered mode (power threshold, loudest source, latch; its ``sensor_mount`` is
            replaced by ``mic_mount``); default 12 dB, the rendered mode's for MUSIC.
    """

    laser_mount: Pose2D = field(default_factory=lambda: Pose2D(0.4127, 0.0, 0.0))
    camera_mount: Pose2D = field(default_factory=lambda: Pose2D(0.2, 0.0, 0.0))
    mic_mount: Pose2D = field(default_factory=lambda: Pose2D(0.2, 0.0, 0.0))
    laser_height_m: float = 0.466
    camera_height_m: float = 1.0
    laser_fov_rad: float = math.radians(270.0)
    laser_max_range_m: float = 20.0
    camera_hfov_rad: float = math.radians(62.0)
    camera_width_px: int = 640
    camera_height_px: int = 480
    leg_rate_hz: float = 10.0
    torso_rate_hz: float = 5.0
    sound_rate_hz: float = 4.0
    ambient_noise_db_spl: float = 40.0
    false_positives: bool = True
    torso: TorsoParams = field(default_factory=lambda: TorsoParams(range_fit=SIM_KINECT_RANGE_FIT))
    sound: SoundParams = field(default_factory=lambda: SoundParams(power_threshold=12.0))

    def __post_init__(self) -> None:
        for name in ("leg_rate_hz", "torso_rate_hz", "sound_rate_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise InvalidCommand(f"{name} must be finite and > 0, got {v!r}")


class _Sampler:
    """Samples due on the grid ``k / rate_hz`` (one per call at most, the latest)."""

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = rate_hz
        self.last_k = -1

    def due(self, now_s: float) -> bool:
        k = math.floor(now_s * self.rate_hz + 1e-9)
        if k > self.last_k:
            self.last_k = k
            return True
        return False


class ModelledCues:
    """The modelled-mode :class:`~hwbridge.perception.cues.CueSource` (module docstring).

    Args:
        world: the :class:`~hwbridge.sim.world.SimWorld`.
        people: the :class:`~hwbridge.sim.person.Person` objects to detect.
        robot_uid: PyBullet body id of the robot (excluded from line-of-sight rays).
        robot_pose: returns the robot's true pose (world frame) now.
        model: the cue model (default: the shipped calibration).
        params: sensor set-up (default: the sim Husky's).
        seed: seed of the detection draws; ``None`` takes a stream from the world.
        call: runs a callable on the thread that steps the world (default: directly).
    """

    mode: Literal["modelled"] = "modelled"

    def __init__(
        self,
        world: Any,
        people: Sequence[Any],
        *,
        robot_uid: int,
        robot_pose: Callable[[], Pose2D],
        model: CueModel | None = None,
        params: ModelledCueParams | None = None,
        seed: int | None = None,
        call: Callable[[Callable[[], Any]], Any] | None = None,
    ) -> None:
        import dataclasses

        self.world = world
        self.people = list(people)
        self.robot_uid = int(robot_uid)
        self.robot_pose = robot_pose
        self.model = model or CueModel.load()
        self.params = p = params or ModelledCueParams()
        self.rng = world.spawn_rng() if seed is None else np.random.default_rng(seed)
        self._call = call
        self._torso = TorsoDetector(dataclasses.replace(p.torso, sensor_mount=p.camera_mount))
        self.sound_observer = SoundObserver(dataclasses.replace(p.sound, sensor_mount=p.mic_mount))
        self._focal_px = 0.5 * p.camera_width_px / math.tan(0.5 * p.camera_hfov_rad)
        self._legs = _Sampler(p.leg_rate_hz)
        self._torsos = _Sampler(p.torso_rate_hz)
        self._sounds = _Sampler(p.sound_rate_hz)
        self.counts = {"scans": 0, "frames": 0, "sound_frames": 0}

    @classmethod
    def for_scene(
        cls,
        *,
        world: Any,
        robot: Robot,
        people: Sequence[Any],
        mounts: Any = None,
        model: CueModel | None = None,
        seed: int | None = None,
        call: Callable[[Callable[[], Any]], Any] | None = None,
    ) -> ModelledCues:
        """A source for a sim robot (opened by :mod:`hwbridge.sim.robot`) and its people.

        ``mounts`` has ``laser``, ``camera`` and ``microphones`` poses (robot frame), e.g.
        ``cues_rendered.SIM_HUSKY_MOUNTS``; ``None`` keeps :class:`ModelledCueParams`'.
        """
        from hwbridge.sim.robot import sim_body

        body = sim_body(robot)
        params = ModelledCueParams()
        if mounts is not None:
            params = ModelledCueParams(
                laser_mount=mounts.laser, camera_mount=mounts.camera, mic_mount=mounts.microphones
            )
        return cls(
            world,
            people,
            robot_uid=body.uid,
            robot_pose=body.base_pose,
            model=model,
            params=params,
            seed=seed,
            call=call,
        )

    def reset(self) -> None:
        """Forget which samples were taken (e.g. between trials)."""
        for s in (self._legs, self._torsos, self._sounds):
            s.last_k = -1
        self.sound_observer.reset()

    # -- the CueSource ------------------------------------------------------------------------
    def observe(self, robot: Robot, now_s: float) -> Cues:
        """The detections fresh at ``now_s`` (robot clock, s)."""
        want_legs = self._legs.due(now_s)
        want_torso = self._torsos.due(now_s)
        want_sound = self._sounds.due(now_s)
        if not (want_legs or want_torso or want_sound):
            return Cues(now_s)
        truth = self._run(lambda: self._ground_truth(want_legs, want_torso))
        legs = self._draw_legs(truth) if want_legs else ()
        torsos = self._draw_torsos(truth) if want_torso else ()
        sounds: tuple[SoundBearing, ...] = ()
        if want_sound:
            frame = SoundSources(now_s, self._draw_sound(truth), "microphone")
            pose = robot.drive.odometry() if robot.has("drive") else None
            sounds = tuple(self.sound_observer.observe(frame, pose))
        self.counts["scans"] += want_legs
        self.counts["frames"] += want_torso
        self.counts["sound_frames"] += want_sound
        return Cues(now_s, legs, torsos, sounds)

    def _run(self, fn: Callable[[], T]) -> T:
        return fn() if self._call is None else self._call(fn)

    # -- ground truth (on the world's thread) ---------------------------------------------
    def _ground_truth(self, legs: bool, torso: bool) -> dict[str, Any]:
        from hwbridge.sim.laser import cast_rays

        p = self.params
        pose = self.robot_pose()
        laser = pose.compose(p.laser_mount.x_m, p.laser_mount.y_m, p.laser_mount.theta_rad)
        cam = pose.compose(p.camera_mount.x_m, p.camera_mount.y_m, p.camera_mount.theta_rad)
        mic = pose.compose(p.mic_mount.x_m, p.mic_mount.y_m, p.mic_mount.theta_rad)
        people = []
        starts: list[tuple[float, float, float]] = []
        ends: list[tuple[float, float, float]] = []
        for person in self.people:
            if getattr(person, "_removed", False):
                continue
            x, y, yaw = person.pose()
            h = float(person.appearance.height_m)
            entry: dict[str, Any] = {"x": x, "y": y, "yaw": yaw, "h": h, "uid": person.uid}
            if legs:
                pts = person.leg_points_world(p.laser_height_m)
                entry["legs"] = [(q[0], q[1]) for q in pts]
                entry["leg_rays"] = len(starts)
                for q in pts:
                    starts.append((laser.x_m, laser.y_m, p.laser_height_m))
                    ends.append((q[0], q[1], q[2]))
            if torso:
                entry["torso_rays"] = len(starts)
                for z in (h - 0.12, 0.72 * h, 0.58 * h):
                    starts.append((cam.x_m, cam.y_m, p.camera_height_m))
                    ends.append((x, y, z))
            people.append(entry)
        hit: npt.NDArray[np.int64] = np.zeros(0, dtype=np.int64)
        if starts:
            _, hit = cast_rays(
                self.world.client,
                np.asarray(starts),
                np.asarray(ends),
                exclude_bodies=(self.robot_uid,),
            )
        emitters = []
        now = self.world.now()
        for e in list(getattr(self.world, "sound_emitters", ())):
            if e.is_active(now):
                ex, ey, ez = e.position()
                emitters.append((float(ex), float(ey), float(ez), float(e.level_db_spl)))
        for entry in people:
            if "leg_rays" in entry:
                k = entry["leg_rays"]
                entry["leg_visible"] = [
                    bool(hit[k] == entry["uid"]),
                    bool(hit[k + 1] == entry["uid"]),
                ]
            if "torso_rays" in entry:
                k = entry["torso_rays"]
                entry["torso_visible"] = int(np.sum(hit[k : k + 3] == entry["uid"]))
        return {
            "pose": pose,
            "laser": laser,
            "cam": cam,
            "mic": mic,
            "people": people,
            "emitters": emitters,
        }

    # -- draws -----------------------------------------------------------------------------
    def _draw_legs(self, truth: dict[str, Any]) -> tuple[LegDetection, ...]:
        p, m, rng = self.params, self.model, self.rng
        laser: Pose2D = truth["laser"]
        out: list[LegDetection] = []
        for entry in truth["people"]:
            for (lx, ly), visible in zip(entry["legs"], entry["leg_visible"], strict=True):
                dx, dy = lx - laser.x_m, ly - laser.y_m
                r = math.hypot(dx, dy)
                b = wrap_angle(math.atan2(dy, dx) - laser.theta_rad)
                if not visible or abs(b) > 0.5 * p.laser_fov_rad or r > p.laser_max_range_m:
                    continue
                if rng.random() >= m.p_leg(r):
                    continue
                rn = r + float(rng.normal(0.0, m.interp(r, "leg_ranges_m", "leg_range_std_m")))
                bn = b + float(rng.normal(0.0, m.interp(r, "leg_ranges_m", "leg_bearing_std_rad")))
                out.append(self._leg(max(rn, 0.05), bn))
        if p.false_positives:
            for _ in range(int(rng.poisson(m.leg_fp_per_scan))):
                b = float(rng.uniform(-0.5, 0.5)) * p.laser_fov_rad
                out.append(self._leg(float(rng.uniform(0.5, 8.0)), b))
        return tuple(out)

    def _leg(self, range_m: float, bearing_rad: float) -> LegDetection:
        r, b = sensor_to_robot(range_m, bearing_rad, self.params.laser_mount)
        return LegDetection(r, b, r * math.cos(b), r * math.sin(b), "leg", "iav", 0.12)

    def _draw_torsos(self, truth: dict[str, Any]) -> tuple[TorsoDetection, ...]:
        p, m, rng = self.params, self.model, self.rng
        cam: Pose2D = truth["cam"]
        f = self._focal_px
        w = p.camera_width_px
        out: list[TorsoDetection] = []
        for entry in truth["people"]:
            dx, dy = entry["x"] - cam.x_m, entry["y"] - cam.y_m
            d = math.hypot(dx, dy)
            b = wrap_angle(math.atan2(dy, dx) - cam.theta_rad)
            if abs(b) >= 0.5 * p.camera_hfov_rad or d < 0.3:
                continue
            depth = d * math.cos(b)
            yaw = fold_yaw_deg(entry["yaw"] - math.atan2(-dy, -dx))
            seen = entry["torso_visible"] / 3.0 if entry["torso_visible"] >= 2 else 0.0
            p_tp = m.p_torso(d, yaw) * seen
            p_part = m.p_torso_partial(d, yaw) * seen
            u_draw = rng.random()
            if u_draw < p_tp:
                ratio, log_std = m.torso_box_ratio, m.torso_box_log_std
            elif u_draw < p_tp + p_part:  # a box on part of the body (legs, upper body)
                ratio, log_std = m.torso_partial_ratio, m.torso_partial_log_std
            else:
                continue
            h_box = (
                (4.0 / 3.0)
                * f
                * entry["h"]
                / depth
                * ratio
                * math.exp(float(rng.normal(0.0, log_std)))
            )
            u = 0.5 * (w - 1) - f * math.tan(b) + float(rng.normal(0.0, m.torso_centre_std_px))
            out.append(self._torso_det(u, h_box))
        if p.false_positives:
            for _ in range(int(rng.poisson(m.torso_fp_per_frame))):
                out.append(self._torso_det(float(rng.uniform(0, w)), float(rng.uniform(128, 400))))
        return tuple(out)

    def _torso_det(self, u_px: float, h_px: float) -> TorsoDetection:
        p = self.params
        box = BoundingBox(u_px - 0.25 * h_px, 0.5 * (p.camera_height_px - h_px), 0.5 * h_px, h_px)
        r, b = self._torso.locate(box, p.camera_width_px, p.camera_hfov_rad)
        return TorsoDetection(box, 1.0, r, b)

    def _draw_sound(self, truth: dict[str, Any]) -> tuple[SoundSource, ...]:
        """One localisation frame's sources, in the array frame."""
        p, m, rng = self.params, self.model, self.rng
        mic: Pose2D = truth["mic"]
        best: tuple[float, float] | None = None  # (snr, bearing in the array frame)
        for ex, ey, _ez, level in truth["emitters"]:
            dx, dy = ex - mic.x_m, ey - mic.y_m
            d = max(math.hypot(dx, dy), 0.05)
            snr = level - 20.0 * math.log10(d) - p.ambient_noise_db_spl
            if best is None or snr > best[0]:
                best = (snr, wrap_angle(math.atan2(dy, dx) - mic.theta_rad))
        if best is not None and rng.random() < m.p_sound(best[0]):
            snr, az = best
            # behind the linear array: the measured share of windows at the true azimuth,
            # the rest at the front mirror image (no draw when that share is 0, the sim's)
            q = m.sound_p_report_back
            if abs(az) > 0.5 * math.pi and not (q > 0.0 and rng.random() < q):
                az = wrap_angle(math.pi - az)
            az += float(rng.normal(0.0, m.interp(snr, "sound_snr_db", "sound_bearing_std_rad")))
            power = m.interp(snr, "sound_snr_db", "sound_power_db")
            return (SoundSource(wrap_angle(az), power),)
        if p.false_positives and rng.random() < m.sound_fp_per_window:
            az = float(rng.uniform(-0.5, 0.5)) * math.pi
            return (SoundSource(az, float(m.sound_power_db[0])),)
        return ()
