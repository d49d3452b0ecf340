"""Sound-direction observations: localised sources → bearings above a power threshold, latched.

Input: :class:`~hwbridge.types.SoundSources` from the HARK receiver
(:mod:`hwbridge.sensors.hark`) or our MUSIC (:mod:`hwbridge.sensors.doa`). A source counts
when its power exceeds ``power_threshold``; by default only the loudest one is kept (the
paper: "we select the loudest detection found by HARK above a certain threshold").

**Latch.** Callers call a robot occasionally, not continuously, so the last valid
observation is repeated while no new one arrives, for ``latch_s`` after it was made. The
paper says 2 s; the authors' code re-injects the last sound tracks for 5 s. Default: the
paper's 2 s. A latched direction is held fixed in the odometry frame, so a robot that turns
sees it at the right bearing (translation is ignored: a direction has no range).

**Power scale.** HARK's MUSIC power and ours (:mod:`hwbridge.sensors.doa`, dB) are not on a
calibrated common scale; the default threshold, 30, is the seed's launch value for HARK.
Set it for the source in use.

**Front/back mirror of a linear array.** The Kinect's four microphones lie on a line (its y
axis), so a direction ``θ`` and its mirror image about that axis (``π - θ`` in the array
frame) give the same MUSIC spectrum: our MUSIC reports the front one, HARK whichever of the
two nearly equal peaks wins. With ``array_axis_rad`` set (default: the Kinect's, π/2) each
observation carries its other candidate (``SoundBearing.mirror_rad``), and ``mirror`` says
what to do with it:

* ``"reported"``: ignore it, use the reported azimuth only (the seed code's Kalman-filter
  sound grid, the paper's path);
* ``"both"``: always give both candidates (the seed code's older Bayes grid);
* ``"resolve"`` (default): give both until the robot's own rotation tells them apart. The
  mirror axis turns with the robot, the world does not: a source that stays put is heard at
  the same odometry-frame direction from every heading, its mirror image moves by twice the
  turn. A fresh observation is *resolved* when one of its candidates agrees (within
  ``resolve_tolerance_rad``) with a candidate of an observation made at least
  ``resolve_turn_rad`` of heading earlier (within ``resolve_memory_s``) and the other does
  not, or agrees with a direction resolved before (within ``resolve_memory_s``) and the
  other does not. An earlier observation with one candidate on a direction resolved since is
  explained (its other candidate is that source's image) and supports only that direction:
  with several talkers one's image can fall near another's old image, which is no evidence of
  a source there. A resolved observation has ``mirror_rad = None`` and lists in
  ``refuted_rad`` the directions it showed empty (its own other candidate and the
  unmatched candidates of the observations it was checked against), so that the fusion can
  drop evidence built on them. Candidates less than ``resolve_tolerance_rad`` apart (a
  source near the array's axis) are one direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from hwbridge.errors import InvalidCommand
from hwbridge.perception.geometry import as_pose
from hwbridge.types import Odometry, Pose2D, SoundSources, wrap_angle

__all__ = ["KINECT_ARRAY_AXIS_RAD", "MirrorPolicy", "SoundBearing", "SoundObserver", "SoundParams"]

#: The Kinect's microphone line in its own frame: along y (``hwbridge.sensors.kinect_mics``).
KINECT_ARRAY_AXIS_RAD = 0.5 * math.pi
MirrorPolicy = Literal["reported", "both", "resolve"]


@dataclass(frozen=True)
class SoundParams:
    """Sound observer settings.

    Attributes:
        power_threshold: a source is kept when its power is strictly above this (seed
            launch 30; node default 25; HARK units).
        loudest_only: keep only the loudest valid source of each frame (paper).
        latch_s: how long the last valid observation is repeated (paper 2 s; code 5 s).
        sensor_mount: pose of the microphone frame in the robot frame.
        array_axis_rad: direction of a *linear* array's axis in the microphone frame
            (default the Kinect's, π/2); ``None`` for an array that is not linear (no
            front/back mirror).
        mirror: what to do with a linear array's mirror candidate (module docstring):
            ``"reported"``, ``"both"`` or ``"resolve"`` (default).
        resolve_turn_rad: heading change between two observations that tells a source
            from its mirror image (15°: the images then lie 30° apart).
        resolve_tolerance_rad: two directions closer than this are the same (12°, about
            twice MUSIC's bearing error at 0 dB SNR in the calibration).
        resolve_memory_s: how long observations and resolved directions are remembered.
    """

    power_threshold: float = 30.0
    loudest_only: bool = True
    latch_s: float = 2.0
    sensor_mount: Pose2D = field(default_factory=Pose2D)
    array_axis_rad: float | None = KINECT_ARRAY_AXIS_RAD
    mirror: MirrorPolicy = "resolve"
    resolve_turn_rad: float = math.radians(15.0)
    resolve_tolerance_rad: float = math.radians(12.0)
    resolve_memory_s: float = 6.0

    def __post_init__(self) -> None:
        if not self.latch_s >= 0.0:
            raise InvalidCommand("latch_s must be >= 0")
        if self.mirror not in ("reported", "both", "resolve"):
            raise InvalidCommand(f"unknown mirror policy {self.mirror!r}")
        if self.array_axis_rad is not None and not math.isfinite(self.array_axis_rad):
            raise InvalidCommand("array_axis_rad must be finite or None")
        for name in ("resolve_turn_rad", "resolve_tolerance_rad", "resolve_memory_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise InvalidCommand(f"{name} must be finite and > 0, got {v!r}")


@dataclass(frozen=True)
class SoundBearing:
    """One sound-direction observation in the robot frame.

    Attributes:
        bearing_rad: direction, CCW from the robot's +x, in [-pi, pi).
        power: the source's power (units of the localiser).
        measured_stamp_s: when the source was localised (older than the frame if latched).
        latched: ``True`` when repeated from an earlier frame.
        mirror_rad: the other candidate of a linear array (robot frame), ``None`` when
            there is none or it was resolved away (module docstring).
        refuted_rad: directions (robot frame) this observation showed to hold no source
            (the mirror images a resolution ruled out; empty unless it just resolved).
    """

    bearing_rad: float
    power: float
    measured_stamp_s: float
    latched: bool = False
    mirror_rad: float | None = None
    refuted_rad: tuple[float, ...] = ()

    @property
    def candidates_rad(self) -> tuple[float, ...]:
        """The direction and, if unresolved, its mirror image (robot frame)."""
        return (
            (self.bearing_rad,) if self.mirror_rad is None else (self.bearing_rad, self.mirror_rad)
        )


@dataclass
class _Heard:
    """One fresh ambiguous observation, odometry frame (radians)."""

    stamp_s: float
    axis_rad: float
    candidates: tuple[float, float]


def _near(a: float, b: float, tol: float) -> bool:
    return abs(wrap_angle(a - b)) < tol


class SoundObserver:
    """Turns successive :class:`~hwbridge.types.SoundSources` frames into bearings.

    Stateful (the latch, and the observations the mirror resolution remembers); feed frames
    in stamp order, with the robot's odometry pose when it moves.
    """

    def __init__(self, params: SoundParams | None = None) -> None:
        self.params = params or SoundParams()
        self._latched: tuple[SoundBearing, ...] = ()
        self._latched_heading_rad = 0.0
        self._heard: list[_Heard] = []
        self._resolved: list[tuple[float, float]] = []  # (direction odometry frame, stamp)

    def reset(self) -> None:
        """Forget the latched observation and the remembered ones."""
        self._latched = ()
        self._heard.clear()
        self._resolved.clear()

    def observe(
        self, frame: SoundSources, robot_pose: Pose2D | Odometry | None = None
    ) -> list[SoundBearing]:
        """The observations of one frame, or the latched ones if it has none valid.

        A source is valid when its power is above the threshold (a NaN power is not) and its
        azimuth is finite.

        Args:
            frame: the sources of one localisation frame (azimuths in the microphone frame).
            robot_pose: the robot's odometry pose at ``frame.stamp_s``; used to keep latched
                directions fixed in the world while the robot turns, and to tell a linear
                array's source from its mirror image. ``None`` = not moving.
        """
        robot_pose = as_pose(robot_pose)
        p = self.params
        heading = robot_pose.theta_rad if robot_pose is not None else 0.0
        valid = [
            s for s in frame.sources if s.power > p.power_threshold and math.isfinite(s.azimuth_rad)
        ]
        if p.loudest_only and valid:
            valid = [max(valid, key=lambda s: s.power)]
        if valid:
            self._forget(frame.stamp_s)
            mount_yaw = p.sensor_mount.theta_rad
            out = tuple(
                self._candidates(
                    wrap_angle(s.azimuth_rad + mount_yaw), s.power, frame.stamp_s, heading
                )
                for s in valid
            )
            self._latched = tuple(
                SoundBearing(b.bearing_rad, b.power, b.measured_stamp_s, False, b.mirror_rad)
                for b in out
            )
            self._latched_heading_rad = heading
            return list(out)
        if not self._latched:
            return []
        age = frame.stamp_s - self._latched[0].measured_stamp_s
        if age > p.latch_s or age < 0.0:
            self._latched = ()
            return []
        turn = heading - self._latched_heading_rad
        return [
            SoundBearing(
                wrap_angle(b.bearing_rad - turn),
                b.power,
                b.measured_stamp_s,
                True,
                None if b.mirror_rad is None else wrap_angle(b.mirror_rad - turn),
            )
            for b in self._latched
        ]

    # -- the front/back mirror ---------------------------------------------------------------
    def _forget(self, now_s: float) -> None:
        keep = self.params.resolve_memory_s
        self._heard = [h for h in self._heard if 0.0 <= now_s - h.stamp_s <= keep]
        self._resolved = [r for r in self._resolved if 0.0 <= now_s - r[1] <= keep]

    def _candidates(
        self, bearing_rad: float, power: float, stamp_s: float, heading_rad: float
    ) -> SoundBearing:
        """One fresh source (robot frame) with its mirror handled by the policy."""
        p = self.params
        if p.array_axis_rad is None or p.mirror == "reported":
            return SoundBearing(bearing_rad, power, stamp_s)
        axis = wrap_angle(p.array_axis_rad + p.sensor_mount.theta_rad)  # robot frame
        mirror = wrap_angle(2.0 * axis - bearing_rad)
        tol = p.resolve_tolerance_rad
        if _near(bearing_rad, mirror, tol):  # near the axis: one direction
            return SoundBearing(bearing_rad, power, stamp_s)
        if p.mirror == "both":
            return SoundBearing(bearing_rad, power, stamp_s, mirror_rad=mirror)
        # "resolve", in the odometry frame (rotation only: a direction has no range)
        cand = (wrap_angle(bearing_rad + heading_rad), wrap_angle(mirror + heading_rad))
        axis_w = wrap_angle(axis + heading_rad)
        pick, refuted = self._resolve(cand, axis_w)
        self._heard.append(_Heard(stamp_s, axis_w, cand))
        if pick is None:
            return SoundBearing(bearing_rad, power, stamp_s, mirror_rad=mirror)
        chosen = cand[pick]
        self._resolved = [r for r in self._resolved if not _near(r[0], chosen, tol)]
        self._resolved.append((chosen, stamp_s))
        return SoundBearing(
            wrap_angle(chosen - heading_rad),
            power,
            stamp_s,
            refuted_rad=tuple(wrap_angle(r - heading_rad) for r in refuted),
        )

    def _is_resolved(self, direction_rad: float) -> bool:
        """Whether an odometry-frame direction is one resolved as a source (in memory)."""
        tol = self.params.resolve_tolerance_rad
        return any(_near(r, direction_rad, tol) for r, _ in self._resolved)

    def _resolve(self, cand: tuple[float, float], axis_w: float) -> tuple[int | None, list[float]]:
        """Which candidate (0 = reported, 1 = mirror) the memory supports, and the
        directions (odometry frame) the resolution rules out."""
        p = self.params
        tol = p.resolve_tolerance_rad
        a, b = cand
        near_a, near_b = self._is_resolved(a), self._is_resolved(b)
        if near_a != near_b:
            pick = 0 if near_a else 1
            return pick, [cand[1 - pick]]
        votes = [0, 0]
        other: list[list[float]] = [[], []]
        for h in self._heard:
            if abs(wrap_angle(axis_w - h.axis_rad)) < p.resolve_turn_rad:
                continue
            # An observation whose source has been resolved since (one candidate on a
            # resolved direction, the other not) is explained: its other candidate is that
            # source's image, evidence of nothing. Without this, another talker whose image
            # falls near that old image "resolves" to its own image and refutes the real
            # direction and the resolved source's (a chat heard 40 deg beside a caller).
            known = [c for c in h.candidates if self._is_resolved(c)]
            usable = known if len(known) == 1 else list(h.candidates)
            for k in (0, 1):
                hit = [c for c in usable if _near(c, cand[k], tol)]
                if hit:
                    votes[k] += 1
                    other[k] += [c for c in h.candidates if not _near(c, cand[k], tol)]
        if votes[0] > 0 and votes[1] == 0:
            return 0, [b, *other[0]]
        if votes[1] > 0 and votes[0] == 0:
            return 1, [a, *other[1]]
        return None, []
