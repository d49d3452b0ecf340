"""A Kalman face tracker over Haar detections (image plane), after ``autonomy_human``.

The public descendant of paper 1's face scorer (``AutonomyLab/autonomy_hri``, package
``autonomy_human``, which cites paper 1 for its neighbour-count score) tracks the face with a
Kalman filter on position, velocity and size, trusts a detection more the more neighbours it
has, and only reports a face after several consecutive detections. This module does the same
with ``filterpy``, for several candidate faces at once:

* **State** per track: ``(u, v, du/dt, dv/dt, s)`` — box centre (pixels), its velocity
  (pixels/s) and the box side (pixels); constant-velocity motion for the centre, a random
  walk for the size. **Measurement**: ``(u, v, s)`` of a Haar box.
* **Noise scales with the face**: the process noise is a white acceleration of
  ``accel_std_faces_s2`` face sizes/s² and a size random walk of ``size_std_frac_sqrt_s``
  per sqrt(second); the measurement noise is ``meas_std_frac`` of the face size, scaled by
  ``clamp(1 - neighbors / neighbors_full, meas_scale_min, 1)`` (``autonomy_human``'s
  ``R = clamp(1 - n/40, 0, 1)``: a strong cluster is a precise one).
* **Gating and association**: a detection may update a track when its squared Mahalanobis
  distance from the track's prediction is below ``gate_chi2`` (chi-square, 3 dof); pairs are
  assigned greedily, nearest first. A detection no track takes starts a *tentative* track.
* **Confirmation and loss**: a track is confirmed after ``confirm_hits`` consecutive
  detections (``autonomy_human``: more than 6 for its LOST -> DETECT -> TRACK states; we
  default to 3, i.e. 0.1 s at 30 fps, so the election reacts quickly) and removed after
  ``max_misses`` consecutive frames without one (``autonomy_human``: more than 6). A
  tentative track that misses once is removed.
* **The user's face** is the *primary* track: once chosen it stays primary while it lives
  (so a second face, or a persistent false alarm, does not steal the score); when it is lost
  the confirmed track with the highest mean neighbour count over its last
  ``score_window`` frames takes over.

A single spurious cluster elsewhere in the scene therefore never becomes the user's face:
it starts a tentative track that dies at the next frame.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from filterpy.kalman import KalmanFilter

from hwbridge.errors import InvalidCommand

if TYPE_CHECKING:
    from hwbridge.perception.face import FaceDetection

__all__ = ["FaceTracker", "FaceTrackerParams", "TrackedFace"]


@dataclass(frozen=True)
class FaceTrackerParams:
    """Tracker settings (see the module docstring for what each does and its source)."""

    accel_std_faces_s2: float = 5.0
    size_std_frac_sqrt_s: float = 0.3
    meas_std_frac: float = 0.1
    neighbors_full: float = 40.0
    meas_scale_min: float = 0.1
    #: chi-square 3 dof, 99 %
    gate_chi2: float = 11.34
    confirm_hits: int = 3
    max_misses: int = 6
    score_window: int = 5
    #: a frame gap longer than this (seconds) resets the tracker
    max_gap_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("accel_std_faces_s2", "size_std_frac_sqrt_s", "meas_std_frac", "gate_chi2"):
            v = getattr(self, name)
            if not (v > 0 and math.isfinite(v)):
                raise InvalidCommand(f"{name}={v!r} must be finite and > 0")
        if self.confirm_hits < 1 or self.max_misses < 0 or self.score_window < 1:
            raise InvalidCommand("confirm_hits and score_window must be >= 1, max_misses >= 0")


@dataclass(frozen=True)
class TrackedFace:
    """A snapshot of one face track (pixels, pixels/s)."""

    track_id: int
    u: float
    v: float
    size: float
    vel_u: float
    vel_v: float
    hits: int
    misses: int
    confirmed: bool
    #: a detection updated the track in the latest frame
    detected: bool
    #: neighbours of the latest detection that updated the track
    last_neighbors: int
    #: mean neighbour count over the last ``score_window`` frames (misses count as 0)
    mean_neighbors: float

    @property
    def box(self) -> tuple[float, float, float, float]:
        """``(x, y, w, h)`` of the filtered square box, pixels."""
        return self.u - 0.5 * self.size, self.v - 0.5 * self.size, self.size, self.size


class _Track:
    def __init__(self, track_id: int, det: FaceDetection, p: FaceTrackerParams) -> None:
        self.id = track_id
        self.p = p
        kf = KalmanFilter(dim_x=5, dim_z=3)
        u, v = det.center
        s = det.size
        kf.x = np.array([u, v, 0.0, 0.0, s], dtype=np.float64)
        kf.H = np.array([[1, 0, 0, 0, 0], [0, 1, 0, 0, 0], [0, 0, 0, 0, 1]], dtype=np.float64)
        r = self._r(det)
        vel_var = (2.0 * s) ** 2  # unknown velocity: up to ~2 face sizes per second
        kf.P = np.diag([r[0, 0], r[1, 1], vel_var, vel_var, r[2, 2]])
        self.kf = kf
        self.hits = 1
        self.misses = 0
        self.confirmed = p.confirm_hits <= 1
        self.detected = True
        self.last_neighbors = det.neighbors
        self.recent: deque[int] = deque([det.neighbors], maxlen=p.score_window)

    def _r(self, det: FaceDetection) -> np.ndarray:
        p = self.p
        scale = min(1.0, max(p.meas_scale_min, 1.0 - det.neighbors / p.neighbors_full))
        sd = p.meas_std_frac * det.size
        return np.eye(3) * (sd * sd * scale)

    def predict(self, dt: float) -> None:
        p = self.p
        s = max(float(self.kf.x[4]), 1.0)
        f = np.eye(5)
        f[0, 2] = f[1, 3] = dt
        q = np.zeros((5, 5))
        a2 = (p.accel_std_faces_s2 * s) ** 2
        # discrete white-noise acceleration, per axis
        blk = a2 * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])
        for i, j in ((0, 2), (1, 3)):
            q[np.ix_([i, j], [i, j])] = blk
        q[4, 4] = (p.size_std_frac_sqrt_s * s) ** 2 * dt
        self.kf.predict(F=f, Q=q)

    def mahalanobis2(self, det: FaceDetection) -> float:
        z = np.array([*det.center, det.size])
        h = self.kf.H
        s = h @ self.kf.P @ h.T + self._r(det)
        y = z - h @ self.kf.x
        return float(y @ np.linalg.solve(s, y))

    def correct(self, det: FaceDetection) -> None:
        self.kf.update(np.array([*det.center, det.size]), R=self._r(det))
        self.hits += 1
        self.misses = 0
        self.detected = True
        self.last_neighbors = det.neighbors
        self.recent.append(det.neighbors)
        if self.hits >= self.p.confirm_hits:
            self.confirmed = True

    def miss(self) -> None:
        self.misses += 1
        self.detected = False
        self.recent.append(0)
        if not self.confirmed:
            self.hits = 0

    def snapshot(self) -> TrackedFace:
        x = self.kf.x
        return TrackedFace(
            track_id=self.id,
            u=float(x[0]),
            v=float(x[1]),
            size=float(x[4]),
            vel_u=float(x[2]),
            vel_v=float(x[3]),
            hits=self.hits,
            misses=self.misses,
            confirmed=self.confirmed,
            detected=self.detected,
            last_neighbors=self.last_neighbors,
            mean_neighbors=float(np.mean(self.recent)),
        )


class FaceTracker:
    """Tracks candidate faces across frames and names the user's (see the module docstring)."""

    def __init__(self, params: FaceTrackerParams | None = None) -> None:
        self.params = params or FaceTrackerParams()
        self._tracks: list[_Track] = []
        self._primary: int | None = None
        self._next_id = 1
        self._last_t: float | None = None

    def reset(self) -> None:
        """Forget every track."""
        self._tracks.clear()
        self._primary = None
        self._last_t = None

    @property
    def tracks(self) -> list[TrackedFace]:
        """Snapshots of every live track (tentative and confirmed)."""
        return [t.snapshot() for t in self._tracks]

    @property
    def primary(self) -> TrackedFace | None:
        """The user's face, or ``None`` when no track is confirmed."""
        for t in self._tracks:
            if t.id == self._primary:
                return t.snapshot()
        return None

    def predicted(self, stamp_s: float) -> list[tuple[float, float, float]]:
        """Where each live track expects its face at ``stamp_s``: ``(u, v, size)``, pixels.

        Constant velocity from the latest state, without changing the tracker (for
        choosing where to look in the next frame). Empty when the gap since the last
        frame would reset the tracker.
        """
        t = float(stamp_s)
        if self._last_t is None or not math.isfinite(t):
            return []
        dt = max(0.0, t - self._last_t)
        if dt > self.params.max_gap_s:
            return []
        return [
            (
                float(tr.kf.x[0] + tr.kf.x[2] * dt),
                float(tr.kf.x[1] + tr.kf.x[3] * dt),
                float(tr.kf.x[4]),
            )
            for tr in self._tracks
        ]

    def predicted_track(self, track_id: int, stamp_s: float) -> tuple[float, float, float] | None:
        """:meth:`predicted` for the live track ``track_id`` only; ``None`` when it is not
        live or the gap would reset the tracker."""
        preds = self.predicted(stamp_s)
        for tr, pred in zip(self._tracks, preds, strict=False):
            if tr.id == track_id:
                return pred
        return None

    def update(self, detections: Sequence[FaceDetection], stamp_s: float) -> TrackedFace | None:
        """Advance to ``stamp_s`` with this frame's detections; return the user's face.

        Raises:
            InvalidCommand: ``stamp_s`` is not finite or goes backwards.
        """
        t = float(stamp_s)
        if not math.isfinite(t):
            raise InvalidCommand(f"stamp {stamp_s!r} must be finite")
        if self._last_t is not None:
            if t < self._last_t:
                raise InvalidCommand(f"stamp {t} is before the previous frame's {self._last_t}")
            if t - self._last_t > self.params.max_gap_s:
                self.reset()
        dt = 0.0 if self._last_t is None else t - self._last_t
        self._last_t = t
        for tr in self._tracks:
            tr.predict(dt)
        pairs: list[tuple[float, int, int]] = []
        for ti, tr in enumerate(self._tracks):
            for di, det in enumerate(detections):
                d2 = tr.mahalanobis2(det)
                if d2 < self.params.gate_chi2:
                    pairs.append((d2, ti, di))
        pairs.sort()
        used_t: set[int] = set()
        used_d: set[int] = set()
        for _, ti, di in pairs:
            if ti in used_t or di in used_d:
                continue
            used_t.add(ti)
            used_d.add(di)
            self._tracks[ti].correct(detections[di])
        keep: list[_Track] = []
        for ti, tr in enumerate(self._tracks):
            if ti not in used_t:
                tr.miss()
            alive = tr.misses <= self.params.max_misses if tr.confirmed else tr.misses == 0
            if alive:
                keep.append(tr)
        for di, det in enumerate(detections):
            if di not in used_d:
                keep.append(_Track(self._next_id, det, self.params))
                self._next_id += 1
        self._tracks = keep
        ids = {tr.id for tr in keep if tr.confirmed}
        if self._primary not in ids:
            confirmed = [tr for tr in keep if tr.confirmed]
            self._primary = (
                max(confirmed, key=lambda tr: (float(np.mean(tr.recent)), tr.hits)).id
                if confirmed
                else None
            )
        return self.primary
