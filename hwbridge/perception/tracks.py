"""Banks of Kalman filters, one per modality, tracking people as polar points.

As in the seed system each track is a :class:`filterpy.kalman.KalmanFilter` over
``(range_m, bearing_rad)`` in the robot frame with identity dynamics (people are not
modelled as moving), ``H = I``, and ``Q = R``; the covariance is kept diagonal (the seed
drops the off-diagonal terms every cycle; here they are dropped after the prediction, so a
bearing innovation never moves the range; ``keep_correlation=True`` keeps them).

One :meth:`TrackBank.update` (the seed's 5 Hz spin), given this cycle's measurements:

1. **predict**: every track is carried through the robot's motion since the last update
   (from two odometry poses; ``motion_model="exact"`` = SE(2) transform with the Jacobian
   applied to the covariance, ``"seed"`` = the seed's polar shortcut) and ``Q`` is added;
2. **associate**: each track takes its nearest measurement if it lies inside the gate
   (Euclidean distance for legs, absolute wrapped bearing difference for torso and sound;
   the seed uses a signed, unwrapped difference there, which lets any measurement on one
   side through — not replicated);
3. **correct** matched tracks with ``R``;
4. **spawn** a track for each measurement no track took: initial variance
   ``initial_variance`` (1e-6 in the seed), predicted (``+ Q``) and corrected with it, as the
   seed does to a new track in the cycle that creates it;
5. **merge** tracks closer than the merge distance (same metric as the gate) into one at
   their mean position; the seed resets the merged variance to the initial variance
   (``merge_resets_variance=True``, over-confident), else the two are fused by information.
   The seed merges *before* the cycle's predict and correct, so the reset variance then
   goes through them: a merged track leaves the cycle with ``initial + Q`` corrected by
   ``R`` (about ``Q / 2`` with ``Q = R``) when either track was measured, ``initial + Q``
   when neither was. Here the merge comes after the correction, so the reset variance is
   carried through the same two steps (:meth:`TrackBank._combine`); left at the bare
   initial variance (1e-6), a merged track would render as one cell or none (the grid
   floors the standard deviation at 1 mm / 1 mrad) where the seed renders a normal of
   the modality's usual width;
6. **delete** tracks whose range or bearing variance reaches its threshold.

With the seed's numbers a leg or sound track survives 4 missed cycles and a torso track 1.

**A cycle without measurements** (the paper, section III-B.1: a track that receives no
measurement "only [has] the prediction step of the filter performed - retaining the track
but increasing uncertainty. Once a track's uncertainty exceeds a threshold it is removed"):
every track is predicted (``P + Q``), none is corrected, and a track whose variance reaches
its deletion threshold goes. That is the default of every bank (``hold_s = 0``).

**Hold (the seed code, not the paper).** The authors' leg and torso nodes do something
else: when the detector's message is empty and the last non-empty one is less than 1 s old,
they re-inject the last tracks as this cycle's measurements, so every track, real or
phantom, is corrected with its own mean. ``hold_s > 0`` does the same (a cycle with no
measurement at all, less than ``hold_s`` after the last cycle that had one);
:data:`LEG_TRACKS_SEED_CODE` and :data:`TORSO_TRACKS_SEED_CODE` are the seed code's banks.
It is not the default because it is not the paper's method and because it keeps tracks
that nothing measures alive indefinitely whenever empty and non-empty cycles alternate
(a track missed in a cycle with measurements elsewhere and re-injected in the next empty
one has a bounded variance: a leg false positive lived for tens of seconds in Exp C).
Sound latching lives in :mod:`hwbridge.perception.sound` (the paper's 2 s latch of the
last direction), so the sound bank has no hold in either variant.

Bearing variances are the seed's numbers as written: the seed places ``from_degrees(x)``
directly as a variance, so leg bearing Q = 0.01745 rad² (std 7.6°), not (1°)².
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from filterpy.kalman import KalmanFilter

from hwbridge.errors import InvalidCommand
from hwbridge.perception.geometry import MotionModel, as_pose, displacement, transform_polar
from hwbridge.types import Odometry, Pose2D, wrap_angle

__all__ = [
    "LEG_TRACKS",
    "LEG_TRACKS_SEED_CODE",
    "SOUND_TRACKS",
    "TORSO_TRACKS",
    "TORSO_TRACKS_SEED_CODE",
    "Track",
    "TrackBank",
    "TrackParams",
]

FloatArray = npt.NDArray[np.float64]
GateMetric = Literal["euclidean", "bearing"]


@dataclass(frozen=True)
class TrackParams:
    """One modality's track-bank settings (the seed's table; variances in m² and rad²).

    Attributes:
        q_range_m2, q_bearing_rad2: process noise per update (``Q``), also ``R`` unless
            ``r_*`` are given.
        r_range_m2, r_bearing_rad2: measurement noise (``None`` = equal to ``Q``, the seed).
        gate_metric: ``"euclidean"`` (metres) or ``"bearing"`` (radians).
        gate: association gate in the metric's unit (strict ``<``).
        merge_distance: tracks closer than this (same metric) are merged.
        delete_range_var_m2, delete_bearing_var_rad2: a track is deleted when a variance
            reaches this.
        initial_variance: variance of a new track (both components).
        merge_resets_variance: merged tracks restart at ``initial_variance`` (seed), then
            take this cycle's predict and correction as in the seed's order (step 5).
        hold_s: re-inject the tracks as their own measurements in a cycle without any
            measurement less than this after the last cycle with one (the seed code: 1 s
            for legs and torso; the paper and the default: 0, predict only).
        motion_model: ``"exact"`` SE(2) compensation or the ``"seed"``'s polar shortcut.
        keep_correlation: keep the off-diagonal covariance (seed: dropped).
        nominal_range_m: range given to bearing-only measurements (seed sound: 26 m).
    """

    q_range_m2: float
    q_bearing_rad2: float
    gate_metric: GateMetric
    gate: float
    merge_distance: float
    delete_range_var_m2: float
    delete_bearing_var_rad2: float
    r_range_m2: float | None = None
    r_bearing_rad2: float | None = None
    initial_variance: float = 1e-6
    merge_resets_variance: bool = True
    hold_s: float = 0.0
    motion_model: MotionModel = "exact"
    keep_correlation: bool = False
    nominal_range_m: float = 26.0

    def __post_init__(self) -> None:
        if self.gate_metric not in ("euclidean", "bearing"):
            raise InvalidCommand(f"unknown gate_metric {self.gate_metric!r}")
        if self.motion_model not in ("exact", "seed"):
            raise InvalidCommand(f"unknown motion_model {self.motion_model!r}")
        if not (self.q_range_m2 > 0 and self.q_bearing_rad2 > 0 and self.initial_variance > 0):
            raise InvalidCommand("variances must be > 0")

    @property
    def q(self) -> FloatArray:
        """``Q`` as a 2x2 matrix."""
        return np.diag([self.q_range_m2, self.q_bearing_rad2])

    @property
    def r(self) -> FloatArray:
        """``R`` as a 2x2 matrix."""
        rr = self.q_range_m2 if self.r_range_m2 is None else self.r_range_m2
        rb = self.q_bearing_rad2 if self.r_bearing_rad2 is None else self.r_bearing_rad2
        return np.diag([rr, rb])


_DEG = math.radians(1.0)

#: Legs: Q = R = (0.1 m², 1° as rad); gate and merge 1 m; delete at 0.5 m² / 5° as rad
#: (4 missed cycles survive); no hold (the paper).
LEG_TRACKS = TrackParams(0.1, _DEG, "euclidean", 1.0, 1.0, 0.5, 5 * _DEG)
#: Torso: Q = R = (2 m², 2° as rad); gate and merge 10° of bearing; delete 5 m² / 5°
#: (1 missed cycle survives); no hold (the paper).
TORSO_TRACKS = TrackParams(2.0, 2 * _DEG, "bearing", 10 * _DEG, 10 * _DEG, 5.0, 5 * _DEG)
#: The seed code's leg bank: :data:`LEG_TRACKS` with its 1 s re-injection hold.
LEG_TRACKS_SEED_CODE = dataclasses.replace(LEG_TRACKS, hold_s=1.0)
#: The seed code's torso bank: :data:`TORSO_TRACKS` with its 1 s re-injection hold.
TORSO_TRACKS_SEED_CODE = dataclasses.replace(TORSO_TRACKS, hold_s=1.0)
#: Sound: Q = R = (7 m², 1° as rad); gate and merge 30° of bearing; delete 35 m² / 5°.
SOUND_TRACKS = TrackParams(7.0, _DEG, "bearing", 30 * _DEG, 30 * _DEG, 35.0, 5 * _DEG)


@dataclass(frozen=True)
class Track:
    """A snapshot of one track: polar mean and covariance in the robot frame."""

    id: int
    range_m: float
    bearing_rad: float
    covariance: FloatArray
    age_updates: int
    missed_updates: int

    @property
    def range_std_m(self) -> float:
        """Standard deviation of the range, metres."""
        return math.sqrt(float(self.covariance[0, 0]))

    @property
    def bearing_std_rad(self) -> float:
        """Standard deviation of the bearing, radians."""
        return math.sqrt(float(self.covariance[1, 1]))

    @property
    def x_m(self) -> float:
        """Forward coordinate, metres."""
        return self.range_m * math.cos(self.bearing_rad)

    @property
    def y_m(self) -> float:
        """Leftward coordinate, metres."""
        return self.range_m * math.sin(self.bearing_rad)


class _Filter:
    """A filterpy filter plus the bookkeeping of one track."""

    def __init__(self, track_id: int, z: FloatArray, p: TrackParams) -> None:
        kf: Any = KalmanFilter(dim_x=2, dim_z=2, dim_u=2)
        kf.x = z.reshape(2, 1).copy()
        kf.P = np.eye(2) * p.initial_variance
        kf.F = np.eye(2)
        kf.H = np.eye(2)
        kf.B = np.eye(2)
        kf.Q = p.q
        kf.R = p.r
        self.kf = kf
        self.id = track_id
        self.age = 0
        self.missed = 0

    @property
    def mean(self) -> FloatArray:
        return np.asarray(self.kf.x, dtype=np.float64).reshape(2)

    def set_mean(self, m: FloatArray) -> None:
        r, b = float(m[0]), float(m[1])
        if r < 0.0:  # (r, b) and (-r, b + pi) are the same point; keep the range >= 0
            r, b = -r, b + math.pi
        self.kf.x = np.array([[r], [wrap_angle(b)]])

    def predict(self, motion: Pose2D | None, model: MotionModel) -> None:
        if motion is None:
            self.kf.predict()
        else:
            r, b = self.mean
            rn, bn, jac = transform_polar(float(r), float(b), motion, model)
            # Linearised (EKF-style) predict: x = J x + (g(x) - J x) = g(x), P = J P J' + Q.
            u = np.array([[rn], [bn]]) - jac @ self.kf.x
            self.kf.predict(u=u, F=jac)
        self.set_mean(self.mean)

    def correct(self, z: FloatArray) -> None:
        # Innovation on the circle: measure the bearing on the branch nearest the state.
        zz = z.copy()
        zz[1] = float(self.mean[1]) + wrap_angle(float(z[1]) - float(self.mean[1]))
        self.kf.update(zz.reshape(2, 1))
        self.set_mean(self.mean)

    def snapshot(self) -> Track:
        r, b = self.mean
        return Track(
            self.id,
            float(r),
            float(b),
            np.array(self.kf.P, dtype=np.float64),
            self.age,
            self.missed,
        )


class TrackBank:
    """One modality's bank of Kalman filters (see the module docstring for the cycle)."""

    def __init__(self, params: TrackParams) -> None:
        self.params = params
        self._filters: list[_Filter] = []
        self._next_id = 0
        self._last_pose: Pose2D | None = None
        self._last_measurement_s: float | None = None

    @property
    def tracks(self) -> list[Track]:
        """The current tracks."""
        return [f.snapshot() for f in self._filters]

    def reset(self) -> None:
        """Drop every track and the odometry reference."""
        self._filters.clear()
        self._last_pose = None
        self._last_measurement_s = None

    def distance(self, a: FloatArray, b: FloatArray) -> float:
        """Distance between two polar points under the bank's gate metric."""
        if self.params.gate_metric == "bearing":
            return abs(wrap_angle(float(a[1]) - float(b[1])))
        ax, ay = a[0] * math.cos(a[1]), a[0] * math.sin(a[1])
        bx, by = b[0] * math.cos(b[1]), b[0] * math.sin(b[1])
        return math.hypot(ax - bx, ay - by)

    def update(
        self,
        stamp_s: float,
        measurements: Sequence[tuple[float, float]],
        robot_pose: Pose2D | Odometry | None = None,
    ) -> list[Track]:
        """Run one cycle.

        Args:
            stamp_s: the cycle's time on the robot clock, seconds.
            measurements: this cycle's ``(range_m, bearing_rad)`` observations in the robot
                frame; for a bearing-only modality pass ``(nominal_range_m, bearing)`` or use
                :meth:`update_bearings`.
            robot_pose: the odometry pose now (a :class:`~hwbridge.types.Odometry` sample or
                its pose); the motion since the previous call's pose is
                compensated. ``None`` = the robot did not move.

        Returns:
            The tracks after the cycle.

        Raises:
            InvalidCommand: a measurement with a non-finite value or a negative range (the
                bank is left unchanged).
        """
        robot_pose = as_pose(robot_pose)
        p = self.params
        for r, b in measurements:
            if not (math.isfinite(r) and math.isfinite(b) and r >= 0.0):
                raise InvalidCommand(
                    f"measurement ({r!r} m, {b!r} rad) is not a finite polar point"
                )
        motion = None
        if robot_pose is not None:
            if self._last_pose is not None:
                motion = displacement(self._last_pose, robot_pose)
            self._last_pose = robot_pose
        for f in self._filters:
            f.predict(motion, p.motion_model)
            if not p.keep_correlation:
                f.kf.P = np.diag(np.diag(f.kf.P))
        zs = [np.array([float(r), wrap_angle(float(b))]) for r, b in measurements]
        if zs:
            self._last_measurement_s = stamp_s
        elif (
            self._last_measurement_s is not None
            and 0.0 <= stamp_s - self._last_measurement_s < p.hold_s
        ):
            zs = [f.mean.copy() for f in self._filters]
        taken: set[int] = set()
        for f in self._filters:
            f.age += 1
            if zs:
                dists = [self.distance(f.mean, z) for z in zs]
                k = int(np.argmin(dists))
                if dists[k] < p.gate:
                    f.correct(zs[k])
                    f.missed = 0
                    taken.add(k)
                    continue
            f.missed += 1
        for k, z in enumerate(zs):
            if k not in taken:
                nf = _Filter(self._next_id, z, p)
                self._next_id += 1
                nf.kf.predict()
                nf.correct(z)
                nf.age = 1
                self._filters.append(nf)
        self._merge()
        if not p.keep_correlation:
            for f in self._filters:
                f.kf.P = np.diag(np.diag(f.kf.P))
        self._filters = [
            f
            for f in self._filters
            if f.kf.P[0, 0] < p.delete_range_var_m2 and f.kf.P[1, 1] < p.delete_bearing_var_rad2
        ]
        return self.tracks

    def remove(self, track_ids: Collection[int]) -> None:
        """Drop these tracks now (evidence shown to be wrong, e.g. a refuted mirror image)."""
        ids = set(track_ids)
        self._filters = [f for f in self._filters if f.id not in ids]

    def update_bearings(
        self,
        stamp_s: float,
        bearings_rad: Sequence[float],
        robot_pose: Pose2D | Odometry | None = None,
    ) -> list[Track]:
        """:meth:`update` for a bearing-only modality (range = ``nominal_range_m``)."""
        r = self.params.nominal_range_m
        return self.update(stamp_s, [(r, b) for b in bearings_rad], robot_pose)

    def _merge(self) -> None:
        p = self.params
        merged = True
        while merged:
            merged = False
            for i in range(len(self._filters)):
                for j in range(i + 1, len(self._filters)):
                    a, b = self._filters[i], self._filters[j]
                    if self.distance(a.mean, b.mean) >= p.merge_distance:
                        continue
                    self._combine(a, b)
                    del self._filters[j]
                    merged = True
                    break
                if merged:
                    break

    def _combine(self, a: _Filter, b: _Filter) -> None:
        """Merge track ``b`` into ``a`` (the older id survives)."""
        p = self.params
        ma, mb = a.mean, b.mean
        mb_near = np.array([mb[0], ma[1] + wrap_angle(float(mb[1] - ma[1]))])
        if p.merge_resets_variance:
            a.set_mean(0.5 * (ma + mb_near))
            # the seed's reset, then this cycle's predict (+ Q) and, if either track was
            # measured this cycle, its correction with R (module docstring, step 5)
            var = np.full(2, p.initial_variance) + np.diag(p.q)
            if a.missed == 0 or b.missed == 0:
                rr = np.diag(p.r)
                var = var * rr / (var + rr)
            a.kf.P = np.diag(var)
        else:
            ia, ib = np.linalg.inv(a.kf.P), np.linalg.inv(b.kf.P)
            cov = np.linalg.inv(ia + ib)
            a.set_mean(cov @ (ia @ ma + ib @ mb_near))
            a.kf.P = cov
        if b.id < a.id:
            a.id = b.id
        a.age = max(a.age, b.age)
        a.missed = min(a.missed, b.missed)
