"""Modelled paper-1 perception: face scores and gesture decisions drawn from calibrated models.

For many-trial sweeps, rendering three cameras and running Haar and dense optical flow on
every frame is too slow. :class:`ModelledPerception` replaces both with draws from
:class:`P1PerceptionModel`, fitted on the *rendered* mode by ``hwbridge calibrate
p1-perception`` (:mod:`hwbridge.perception.calibrate_p1_cli`) and shipped as
``hwbridge/perception/models/p1_perception.json``:

* **face score** vs (distance from the camera to the face, m; head yaw relative to the
  camera, i.e. the angle between the face's forward direction and the direction from the
  face to the camera, rad): a grid of the mean and standard deviation of the rendered
  ``FaceScorer`` score and the probability that a face is scored at all. A draw is
  ``round(mean + std * n_t)`` (0 with probability ``1 - p_detect``), where ``n_t`` is an
  AR(1) process per robot with lag-one correlation :attr:`P1PerceptionModel.score_rho`
  per tick (rendered scores of consecutive frames are strongly correlated; independent
  draws would flip elections far more often than the rendered mode does). Outside the
  camera's field of view the score is 0: horizontally (bearing vs the model's
  ``hfov_rad``) and, when the view gives the face's elevation and the model its
  ``vfov_rad``, vertically too (:func:`face_in_view`: the whole face box, half side
  :data:`FACE_HALF_M`, inside the frame). The vertical test is geometry, per person: the
  Create's camera, 0.30 m up and tilted 30 deg up, loses a tall (1.95 m) user's face above
  the top of the frame nearer than ~1.4 m and a short (1.55 m) one's nearer than ~1.0 m
  (``benchmarks/face_curve.py --tilt-sweep``); averaging that cliff
  into the grid (as a detection probability per tick) would select robots that cannot see
  the user. The grid is therefore calibrated on faces in view only.
* **gesture decision** vs distance: for a wave that is under way while the robot listens,
  the decision comes ``latency ~ N(mean, std)`` (measured from the wave's start
  with a full window) after the wave starts, and no earlier than one window after
  listening started (the recogniser's history is reset while not listening); it is the
  waved side with probability ``p_correct``, the other side with ``p_mirror``, and nothing
  otherwise. While the user does not wave, false commands arrive at ``false_rate_hz``.

What the models do not capture: scene clutter (a second face, a poster), lighting
changes, motion blur, the head turning *during* a wave, partial occlusion by another
robot, per-person appearance (the grid is averaged over the calibration's people).
"""

from __future__ import annotations

import functools
import importlib.resources
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hwbridge.errors import ConfigError
from hwbridge.perception.onset import OnsetGate
from hwbridge.robot import Robot

__all__ = [
    "FACE_HALF_M",
    "FaceGrid",
    "GestureCurve",
    "ModelledPerception",
    "P1PerceptionModel",
    "UserView",
    "default_model_path",
    "face_in_view",
    "user_view",
]

FloatArray = npt.NDArray[np.float64]

#: Half the side of the Haar face box of the simulated person, metres (the box is ~0.14 m:
#: 25 px at 3 m on a 640 px, 60 deg camera).
FACE_HALF_M = 0.07
_DEFAULT_GATE = OnsetGate()


def face_in_view(elevation_rad: float, distance_m: float, vfov_rad: float) -> bool:
    """Whether a face box centred ``elevation_rad`` above the optical axis (camera frame,
    vertical image angle), ``distance_m`` away, lies wholly inside a ``vfov_rad`` tall
    frame."""
    half = math.atan2(FACE_HALF_M, max(distance_m, 1e-6))
    return abs(elevation_rad) + half <= 0.5 * vfov_rad


def default_model_path() -> Path:
    """The shipped model (``hwbridge/perception/models/p1_perception.json``)."""
    ref = importlib.resources.files("hwbridge.perception") / "models" / "p1_perception.json"
    return Path(str(ref))


def _interp1(xs: FloatArray, ys: FloatArray, x: float) -> float:
    return float(np.interp(x, xs, ys))


def _interp2(xs: FloatArray, ys: FloatArray, grid: FloatArray, x: float, y: float) -> float:
    """Bilinear interpolation on a (len(xs), len(ys)) grid, clamped at the edges.

    Interpolates along ``ys`` in the two rows that bracket ``x`` only: the outer
    ``np.interp`` reads no other entry of the column, so the result is the same as
    interpolating every row first.
    """
    n = len(xs)
    col = np.zeros(n, dtype=np.float64)
    j = min(max(int(np.searchsorted(xs, x, side="right")) - 1, 0), max(n - 2, 0))
    for i in range(j, min(j + 2, n)):
        col[i] = np.interp(y, ys, grid[i])
    return float(np.interp(x, xs, col))


@dataclass(frozen=True)
class FaceGrid:
    """Face score statistics on a grid of distance (m) x |relative head yaw| (rad)."""

    distances_m: tuple[float, ...]
    yaws_rad: tuple[float, ...]
    mean: tuple[tuple[float, ...], ...]
    std: tuple[tuple[float, ...], ...]
    p_detect: tuple[tuple[float, ...], ...]

    def __post_init__(self) -> None:
        shape = (len(self.distances_m), len(self.yaws_rad))
        for name in ("mean", "std", "p_detect"):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != shape or not np.all(np.isfinite(arr)):
                raise ConfigError(f"face grid {name} must be finite of shape {shape}")
        if list(self.distances_m) != sorted(self.distances_m) or list(self.yaws_rad) != sorted(
            self.yaws_rad
        ):
            raise ConfigError("face grid axes must be increasing")

    @functools.cached_property
    def _arrays(self) -> tuple[FloatArray, ...]:
        return tuple(
            np.asarray(v, dtype=np.float64)
            for v in (self.distances_m, self.yaws_rad, self.mean, self.std, self.p_detect)
        )

    def stats(self, distance_m: float, yaw_rad: float) -> tuple[float, float, float]:
        """(mean, std, p_detect) at a distance and relative head yaw."""
        d, y, mean, std, p_detect = self._arrays
        a = abs(yaw_rad)
        return (
            _interp2(d, y, mean, distance_m, a),
            _interp2(d, y, std, distance_m, a),
            _interp2(d, y, p_detect, distance_m, a),
        )


@dataclass(frozen=True)
class GestureCurve:
    """Gesture decision statistics vs distance (m)."""

    distances_m: tuple[float, ...]
    latency_mean_s: tuple[float, ...]
    latency_std_s: tuple[float, ...]
    p_correct: tuple[float, ...]
    p_mirror: tuple[float, ...]
    false_rate_hz: tuple[float, ...]
    window_s: float

    def __post_init__(self) -> None:
        n = len(self.distances_m)
        for name in ("latency_mean_s", "latency_std_s", "p_correct", "p_mirror", "false_rate_hz"):
            v = getattr(self, name)
            if len(v) != n or not all(math.isfinite(x) and x >= 0 for x in v):
                raise ConfigError(f"gesture curve {name} must be {n} finite values >= 0")
        if any(c + m > 1.0 + 1e-9 for c, m in zip(self.p_correct, self.p_mirror, strict=True)):
            raise ConfigError("p_correct + p_mirror must not exceed 1")

    def at(self, distance_m: float) -> dict[str, float]:
        d = np.asarray(self.distances_m)
        return {
            name: _interp1(d, np.asarray(getattr(self, name)), distance_m)
            for name in (
                "latency_mean_s",
                "latency_std_s",
                "p_correct",
                "p_mirror",
                "false_rate_hz",
            )
        }


@dataclass(frozen=True)
class P1PerceptionModel:
    """The calibrated models (see the module docstring) and how they were made."""

    face: FaceGrid
    gesture: GestureCurve
    hfov_rad: float
    score_rho: float = 0.9
    provenance: Mapping[str, Any] | None = None
    #: vertical field of view, radians (``None``: no vertical test, older models)
    vfov_rad: float | None = None

    def to_dict(self) -> dict[str, Any]:
        f, g = self.face, self.gesture
        return {
            "format": "hwbridge.p1_perception/1",
            "hfov_rad": self.hfov_rad,
            "vfov_rad": self.vfov_rad,
            "score_rho": self.score_rho,
            "face": {
                "distances_m": list(f.distances_m),
                "yaws_rad": list(f.yaws_rad),
                "mean": [list(r) for r in f.mean],
                "std": [list(r) for r in f.std],
                "p_detect": [list(r) for r in f.p_detect],
            },
            "gesture": {
                "distances_m": list(g.distances_m),
                "latency_mean_s": list(g.latency_mean_s),
                "latency_std_s": list(g.latency_std_s),
                "p_correct": list(g.p_correct),
                "p_mirror": list(g.p_mirror),
                "false_rate_hz": list(g.false_rate_hz),
                "window_s": g.window_s,
            },
            "provenance": dict(self.provenance or {}),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> P1PerceptionModel:
        if d.get("format") != "hwbridge.p1_perception/1":
            raise ConfigError(f"not a p1 perception model (format {d.get('format')!r})")
        f, g = d["face"], d["gesture"]

        def t2(rows: Sequence[Sequence[float]]) -> tuple[tuple[float, ...], ...]:
            return tuple(tuple(float(x) for x in r) for r in rows)

        def t1(xs: Sequence[float]) -> tuple[float, ...]:
            return tuple(float(x) for x in xs)

        return cls(
            FaceGrid(
                t1(f["distances_m"]),
                t1(f["yaws_rad"]),
                t2(f["mean"]),
                t2(f["std"]),
                t2(f["p_detect"]),
            ),
            GestureCurve(
                t1(g["distances_m"]),
                t1(g["latency_mean_s"]),
                t1(g["latency_std_s"]),
                t1(g["p_correct"]),
                t1(g["p_mirror"]),
                t1(g["false_rate_hz"]),
                float(g["window_s"]),
            ),
            float(d["hfov_rad"]),
            float(d.get("score_rho", 0.9)),
            d.get("provenance"),
            float(d["vfov_rad"]) if d.get("vfov_rad") is not None else None,
        )

    @classmethod
    def load(cls, path: str | Path | None = None) -> P1PerceptionModel:
        """Load a model file (default: the shipped one)."""
        p = Path(path) if path is not None else default_model_path()
        return cls.from_dict(json.loads(p.read_text()))

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=1) + "\n")


@dataclass(frozen=True)
class UserView:
    """What one robot's camera sees of the user, from ground truth.

    Attributes:
        distance_m: camera to face, metres.
        rel_yaw_rad: face forward direction vs the direction face -> camera, radians.
        bearing_rad: direction of the face in the camera frame (0 = optical axis), radians.
        waving: ``"left"`` / ``"right"`` while an arm waves, else ``None``.
        wave_start_s: when the current wave started (sim time), or ``None``.
        elevation_rad: angle of the face centre above the optical axis in the image's
            vertical direction (``atan(z / x)`` in the camera frame), radians; ``None``
            when unknown (no vertical field-of-view test).
    """

    distance_m: float
    rel_yaw_rad: float
    bearing_rad: float
    waving: str | None = None
    wave_start_s: float | None = None
    elevation_rad: float | None = None


def user_view(
    camera_xy: tuple[float, float],
    camera_yaw_rad: float,
    face_xy: tuple[float, float],
    face_forward_xy: tuple[float, float],
    waving: str | None = None,
    wave_start_s: float | None = None,
    elevation_rad: float | None = None,
) -> UserView:
    """The :class:`UserView` of a camera at ``camera_xy`` looking along ``camera_yaw_rad``
    (world frame) of a face at ``face_xy`` pointing along ``face_forward_xy`` (horizontal
    components of the face's forward vector); ``elevation_rad`` is passed through."""
    (cx, cy), (fx, fy), (nx, ny) = camera_xy, face_xy, face_forward_xy
    dx, dy = cx - fx, cy - fy
    rel = math.atan2(nx * dy - ny * dx, nx * dx + ny * dy)
    bearing = math.atan2(-dy, -dx) - camera_yaw_rad
    bearing = math.atan2(math.sin(bearing), math.cos(bearing))
    return UserView(math.hypot(dx, dy), rel, bearing, waving, wave_start_s, elevation_rad)


class ModelledPerception:
    """:class:`~hwbridge.behaviours.select_and_command.P1Perception` drawn from a model.

    Args:
        model: the calibrated model.
        view: returns the robot's :class:`UserView` at a time (ground truth; ``None`` when
            there is no user).
        rng: the draws' stream (seed it per robot for reproducible runs).
        onset_gate: the rendered recogniser's wave-onset gate, modelled
            (:class:`~hwbridge.perception.onset.OnsetGate`; default on): after a reset no
            command is decided until the user has been seen not waving for ``rest_s``
            (from ``settle_s`` after the end of a wave seen while listening: the arm's
            lowering, which the rendered energy still sees), and the decision window
            starts at that rest, so a wave in progress when listening began is never
            taken. ``None``: decisions as before the gate.
    """

    def __init__(
        self,
        model: P1PerceptionModel,
        view: Callable[[float], UserView | None],
        rng: np.random.Generator,
        onset_gate: OnsetGate | None = _DEFAULT_GATE,
    ) -> None:
        self.model = model
        self.view = view
        self.rng = rng
        self.onset_gate = onset_gate
        self._armed = onset_gate is None
        self._saw_wave = False
        self._rest_since: float | None = None
        self._n = float(rng.standard_normal())
        self._listen_since: float | None = None
        self._pending: tuple[float, str | None] | None = None  # (time, label) of this wave
        self._wave_key: float | None = None
        self._last_t: float | None = None

    def face_score(self, robot: Robot, now_s: float) -> int:
        v = self.view(now_s)
        rho = self.model.score_rho
        self._n = rho * self._n + math.sqrt(1.0 - rho * rho) * float(self.rng.standard_normal())
        if v is None or not self.in_view(v):
            return 0
        mean, std, p_detect = self.model.face.stats(v.distance_m, v.rel_yaw_rad)
        if self.rng.uniform() >= p_detect:
            return 0
        return max(0, round(mean + std * self._n))

    def in_view(self, v: UserView) -> bool:
        """The face is inside the camera's frame (bearing; elevation when known)."""
        if abs(v.bearing_rad) > 0.5 * self.model.hfov_rad:
            return False
        vfov = self.model.vfov_rad
        if vfov is None or v.elevation_rad is None:
            return True
        return face_in_view(v.elevation_rad, v.distance_m, vfov)

    def gesture(self, robot: Robot, now_s: float) -> str | None:
        if self._listen_since is None:
            self._listen_since = now_s
        v = self.view(now_s)
        if v is None or not self.in_view(v):  # the recogniser needs the tracked face
            self._rest_since = None  # rest unseen
            return None
        if not self._armed and not self._arm(v, now_s):
            return None
        g = self.model.gesture.at(v.distance_m)
        window = self.model.gesture.window_s
        if v.waving is None or v.wave_start_s is None:
            self._pending, self._wave_key = None, None
            if now_s - self._listen_since < window:
                return None
            p = 1.0 - math.exp(-g["false_rate_hz"] * self._dt(now_s))
            if self.rng.uniform() < p:
                return str(self.rng.choice(["wave_left", "wave_right"]))
            return None
        if self._wave_key != v.wave_start_s:
            self._wave_key = v.wave_start_s
            latency = max(
                0.1, g["latency_mean_s"] + g["latency_std_s"] * float(self.rng.standard_normal())
            )
            # the window must also be full of frames seen since listening started
            due = max(v.wave_start_s + latency, self._listen_since + window)
            u = float(self.rng.uniform())
            side = "wave_left" if v.waving == "left" else "wave_right"
            other = "wave_right" if side == "wave_left" else "wave_left"
            label = (
                side
                if u < g["p_correct"]
                else (other if u < g["p_correct"] + g["p_mirror"] else None)
            )
            self._pending = (due, label)
        if self._pending is not None and now_s >= self._pending[0]:
            label = self._pending[1]
            self._pending = (math.inf, None)
            return label
        return None

    @property
    def armed(self) -> bool:
        """The user has been seen at rest since the last reset (always, without a gate)."""
        return self._armed

    def _arm(self, v: UserView, now_s: float) -> bool:
        gate = self.onset_gate
        assert gate is not None
        if v.waving is not None and v.wave_start_s is not None:
            self._saw_wave, self._rest_since = True, None
            return False
        if self._rest_since is None:
            self._rest_since = now_s + (gate.settle_s if self._saw_wave else 0.0)
        if now_s < self._rest_since + gate.rest_s - 1e-9:
            return False
        self._armed = True
        self._listen_since = self._rest_since  # the window starts at the rest
        return True

    def _dt(self, now_s: float) -> float:
        last = self._last_t
        self._last_t = now_s
        return 0.0 if last is None else max(0.0, now_s - last)

    def reset_gesture(self) -> None:
        self._listen_since = None
        self._pending = None
        self._wave_key = None
        self._last_t = None
        self._armed = self.onset_gate is None
        self._saw_wave = False
        self._rest_since = None
