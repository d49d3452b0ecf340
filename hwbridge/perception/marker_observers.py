"""Where marker fixes come from: a camera (rendered or real), or a model of one.

A :class:`~hwbridge.perception.localiser.MarkerLocaliser` asks its observer for the marker
fixes of this instant (every ``look_period_s``). Two observers give the same thing, a list
of :class:`~hwbridge.perception.localiser.MarkerFix`:

* :class:`CameraMarkerObserver` — the robot's ``camera`` device: ArUco detection and
  IPPE pose (:class:`~hwbridge.perception.markers.MarkerDetector`) on its latest frame, one
  analysis per new frame. On a sim robot the frame is the rendered one (the frame the
  face scorer already asked for is reused: a lazy sim camera renders once per sample).
* :class:`ModelledMarkerObserver` — no image: what the detector would report is drawn from
  the geometry of a camera pose (given by the caller, e.g. the sim camera's ground-truth
  mount pose) and the marker map, for fast many-trial runs. A marker is *visible* when all
  four corners project into the image (``margin_px`` inside), it faces the camera (angle
  between its normal and the direction to the camera below ``max_incidence_rad``), its
  shortest image side is at least ``min_side_px``, it is within ``max_distance_m``, and
  (when an occlusion test is given) one ray from the camera to its centre is clear. A
  visible marker is detected with probability ``p_detect``; its fix is the true base pose
  plus Gaussian noise along the horizontal line of sight (``sigma_along``), across it
  (``sigma_across``) and in heading (``sigma_theta``), each growing with the distance as
  the localiser's noise model does (:class:`MarkerObservationModel`). The defaults were fit
  on the rendered detector by ``python benchmarks/marker_noise_fit.py`` (640 x 480, 60°
  sim camera, 0.2 m markers; figures in ``docs/behaviours_p1.md``).

What the model does not capture: the correlation between a fix's heading and lateral
errors (one corner error moves both), a marker's bias that persists over frames (the
rendered detector's error at one viewpoint is nearly the same frame after frame), the
IPPE flip (a wrong pose candidate; the localiser's tilt check drops most), false or
mis-decoded ids, partial occlusion (one ray only), motion blur, lighting.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from hwbridge.errors import ConfigError
from hwbridge.perception.localiser import (
    CREATE_LAPTOP_CAMERA,
    CameraExtrinsics,
    MarkerFix,
    marker_fix,
)
from hwbridge.perception.markers import (
    R_CAMERA_OPTICAL,
    MarkerDetector,
    MarkerMap,
    _quat_matrix,
    invert,
    transform,
)
from hwbridge.robot import Robot
from hwbridge.types import Image, Pose2D, wrap_angle

__all__ = [
    "CameraMarkerObserver",
    "CameraPose",
    "FitBin",
    "MarkerObservationModel",
    "MarkerObserver",
    "ModelledMarkerObserver",
    "OcclusionTest",
    "base_pose_from_camera",
    "fit_observation_model",
    "fix_errors",
    "sim_occlusion_test",
]

FloatArray = npt.NDArray[np.float64]
#: World position and orientation (xyzw quaternion) of the camera frame (x optical axis,
#: y left, z up), metres.
CameraPose = tuple[Sequence[float], Sequence[float]]
#: ``occluded(from_xyz, to_xyz)``: True when something solid lies between the two points.
OcclusionTest = Callable[[Sequence[float], Sequence[float]], bool]


class MarkerObserver(Protocol):
    """Gives the marker fixes a robot has at ``now_s`` (empty when it sees none)."""

    def observe(self, robot: Robot, now_s: float) -> list[MarkerFix]: ...


# -- from images -----------------------------------------------------------------------------
class CameraMarkerObserver:
    """Marker fixes from the robot's ``camera`` frames (see the module doc).

    Args:
        marker_map: the markers' map poses (their sizes give the poses).
        camera: the camera's mounting on the base.
        detector: the ArUco detector (default: one for the map's dictionary).

    Attributes:
        frames: frames analysed; detections: markers found in them.
    """

    def __init__(
        self,
        marker_map: MarkerMap,
        camera: CameraExtrinsics = CREATE_LAPTOP_CAMERA,
        detector: MarkerDetector | None = None,
    ) -> None:
        self.map = marker_map
        self.camera = camera
        self.detector = detector or MarkerDetector(marker_map.dictionary)
        self._sizes = {mid: m.size_m for mid, m in marker_map.markers.items()}
        self._last_stamp = math.nan
        self.frames = 0
        self.detections = 0

    def observe(self, robot: Robot, now_s: float) -> list[MarkerFix]:
        """The fixes of the latest frame, once per frame (a frame already analysed: none)."""
        if not robot.has("camera"):
            return []
        frame = robot.camera.latest()
        if frame is None or frame.stamp_s == self._last_stamp:
            return []
        self._last_stamp = frame.stamp_s
        return self.fixes(frame)

    def fixes(self, image: Image) -> list[MarkerFix]:
        """Detect the map's markers in ``image``; one fix per marker with a pose."""
        self.frames += 1
        dets = self.detector.detect(image, self._sizes)
        self.detections += len(dets)
        out = []
        for det in dets:
            fix = marker_fix(det, self.map, self.camera, image.focal_length_px)
            if fix is not None:
                out.append(fix)
        return out


# -- modelled --------------------------------------------------------------------------------
@dataclass(frozen=True)
class MarkerObservationModel:
    """Visibility and noise of :class:`ModelledMarkerObserver` (SI units; module doc).

    Noise standard deviations at camera-to-marker distance ``d`` (m) and focal length
    ``f`` (px), with ``g = reference_focal_px / f``: ``sigma_along = along0_m +
    along_per_m2 * g * d**2``, ``sigma_across = across0_m + across_per_m2 * g * d**2``,
    ``sigma_theta = theta0_rad + theta_per_m * g * d``.

    Defaults: fit by ``python benchmarks/marker_noise_fit.py`` on the rendered detector
    (``docs/behaviours_p1.md``).
    """

    along0_m: float = 0.0169
    along_per_m2: float = 0.0044
    across0_m: float = 0.0
    across_per_m2: float = 0.0145
    theta0_rad: float = 0.0
    theta_per_m: float = math.radians(0.79)
    reference_focal_px: float = 554.0
    p_detect: float = 0.979
    min_side_px: float = 12.0
    margin_px: float = 1.0
    max_incidence_rad: float = math.radians(70.0)
    max_distance_m: float = 8.0

    def __post_init__(self) -> None:
        for name in (
            "along0_m",
            "along_per_m2",
            "across0_m",
            "across_per_m2",
            "theta0_rad",
            "theta_per_m",
            "min_side_px",
            "margin_px",
        ):
            v = getattr(self, name)
            if not (v >= 0 and math.isfinite(v)):
                raise ConfigError(f"MarkerObservationModel.{name} must be finite and >= 0")
        if not 0.0 <= self.p_detect <= 1.0:
            raise ConfigError(f"p_detect must be in [0, 1], got {self.p_detect!r}")
        if not 0.0 < self.max_incidence_rad <= math.pi / 2:
            raise ConfigError("max_incidence_rad must be in (0, pi/2]")
        if not (self.max_distance_m > 0 and self.reference_focal_px > 0):
            raise ConfigError("max_distance_m and reference_focal_px must be > 0")

    def sigmas(self, distance_m: float, focal_px: float) -> tuple[float, float, float]:
        """``(sigma_along_m, sigma_across_m, sigma_theta_rad)`` at ``distance_m``."""
        g = self.reference_focal_px / max(focal_px, 1e-6)
        d2 = distance_m * distance_m
        return (
            self.along0_m + self.along_per_m2 * g * d2,
            self.across0_m + self.across_per_m2 * g * d2,
            self.theta0_rad + self.theta_per_m * g * distance_m,
        )


def base_pose_from_camera(
    camera_pose: CameraPose, camera: CameraExtrinsics = CREATE_LAPTOP_CAMERA
) -> tuple[Pose2D, float, float]:
    """The base's planar map pose, tilt (rad) and height (m) from the camera's map pose."""
    pos, quat = camera_pose
    t_map_camera = transform(_quat_matrix(quat), pos)
    t = t_map_camera @ invert(camera.T_base_camera)
    r = t[:3, :3]
    tilt = math.acos(max(-1.0, min(1.0, float(r[2, 2]))))
    yaw = math.atan2(float(r[1, 0]), float(r[0, 0]))
    return Pose2D(float(t[0, 3]), float(t[1, 3]), wrap_angle(yaw)), tilt, float(t[2, 3])


class ModelledMarkerObserver:
    """Marker fixes drawn from geometry (see the module doc). Pure apart from the callables.

    Args:
        marker_map: the markers' map poses.
        camera_pose: the camera frame's map pose now (the scenario gives the sim camera's
            ground-truth mount pose; a behaviour never sees it).
        width, height, focal_px: the modelled camera's image size and focal length (px).
        rng: the noise and detection draws (seeded by the caller).
        model: visibility and noise (:class:`MarkerObservationModel`).
        camera: the camera's mounting on the base.
        occluded: one-ray occlusion test (``None``: nothing occludes).

    Attributes:
        observations: calls that drew; detections: fixes returned.
    """

    def __init__(
        self,
        marker_map: MarkerMap,
        camera_pose: Callable[[], CameraPose],
        width: int,
        height: int,
        focal_px: float,
        rng: np.random.Generator,
        model: MarkerObservationModel | None = None,
        camera: CameraExtrinsics = CREATE_LAPTOP_CAMERA,
        occluded: OcclusionTest | None = None,
    ) -> None:
        if not (width > 0 and height > 0 and focal_px > 0):
            raise ConfigError("width, height and focal_px must be > 0")
        self.map = marker_map
        self.camera_pose = camera_pose
        self.width, self.height, self.focal_px = int(width), int(height), float(focal_px)
        self.rng = rng
        self.model = model or MarkerObservationModel()
        self.camera = camera
        self.occluded = occluded
        ids = sorted(marker_map.markers)
        self._ids = ids
        self._corners = np.stack([marker_map[i].corners_map for i in ids]) if ids else None
        self._centres = np.stack([marker_map[i].center_map for i in ids]) if ids else None
        self._normals = np.stack([marker_map[i].T_map_marker[:3, 2] for i in ids]) if ids else None
        self.observations = 0
        self.detections = 0

    def visible(self, camera_pose: CameraPose) -> list[tuple[int, float]]:
        """``(marker id, distance_m)`` of the markers visible from ``camera_pose``, in id
        order (geometry only: no detection draw)."""
        if self._corners is None or self._centres is None or self._normals is None:
            return []
        m = self.model
        pos = np.asarray(camera_pose[0], dtype=np.float64)
        r_map_cam = _quat_matrix(camera_pose[1])
        r_opt = r_map_cam @ R_CAMERA_OPTICAL  # optical-frame axes in the map
        rel = self._corners - pos  # (n, 4, 3)
        p = rel @ r_opt  # optical coordinates (n, 4, 3)
        z = p[..., 2]
        to_cam = pos - self._centres
        dist = np.linalg.norm(to_cam, axis=1)
        facing = np.einsum("ij,ij->i", self._normals, to_cam) / np.maximum(dist, 1e-9)
        ok = (
            np.all(z > 1e-6, axis=1)
            & (dist <= m.max_distance_m)
            & (facing >= math.cos(m.max_incidence_rad))
        )
        out: list[tuple[int, float]] = []
        f = self.focal_px
        cx, cy = 0.5 * (self.width - 1), 0.5 * (self.height - 1)
        cand = np.flatnonzero(ok)
        if len(cand) == 0:
            return out
        # the corners' pixels of every candidate at once (the same element-wise arithmetic
        # as one marker at a time), then the image-bounds test on all of them
        zc = z[cand]
        us = f * p[cand, :, 0] / zc + cx
        vs = f * p[cand, :, 1] / zc + cy
        inside = (
            (us.min(axis=1) >= m.margin_px)
            & (vs.min(axis=1) >= m.margin_px)
            & (us.max(axis=1) <= self.width - 1 - m.margin_px)
            & (vs.max(axis=1) <= self.height - 1 - m.margin_px)
        )
        for j in np.flatnonzero(inside):
            k = cand[j]
            u, v = us[j], vs[j]
            side = min(math.hypot(u[i] - u[(i + 1) % 4], v[i] - v[(i + 1) % 4]) for i in range(4))
            if side < m.min_side_px:
                continue
            if self.occluded is not None:
                # aim just in front of the marker (it is a quad on a wall)
                target = self._centres[k] + 0.02 * self._normals[k]
                if self.occluded(pos.tolist(), target.tolist()):
                    continue
            out.append((self._ids[k], float(dist[k])))
        return out

    def observe(self, robot: Robot, now_s: float) -> list[MarkerFix]:
        """This instant's fixes (``robot`` is unused: the camera pose comes from the
        callable)."""
        self.observations += 1
        cam = self.camera_pose()
        seen = self.visible(cam)
        if not seen:
            return []
        truth, tilt, height = base_pose_from_camera(cam, self.camera)
        cpos = np.asarray(cam[0], dtype=np.float64)
        out = []
        for mid, dist in seen:
            # draws in a fixed order: detection, then the three noise terms
            draws = self.rng.random(4)
            if draws[0] >= self.model.p_detect:
                continue
            n = self.rng.standard_normal(3)
            sa, sc, st = self.model.sigmas(dist, self.focal_px)
            c = self.map[mid].center_map
            los = math.atan2(float(c[1] - cpos[1]), float(c[0] - cpos[0]))
            ca, sn = math.cos(los), math.sin(los)
            ea, ec = sa * float(n[0]), sc * float(n[1])
            pose = Pose2D(
                truth.x_m + ca * ea - sn * ec,
                truth.y_m + sn * ea + ca * ec,
                wrap_angle(truth.theta_rad + st * float(n[2])),
            )
            out.append(MarkerFix(mid, now_s, pose, dist, tilt, height, self.focal_px))
        self.detections += len(out)
        return out


def sim_occlusion_test(world: Any, ignore_uids: Sequence[int] = ()) -> OcclusionTest:
    """An :data:`OcclusionTest` on a :class:`~hwbridge.sim.world.SimWorld`: one
    ``rayTest`` between the two points; a hit on a body in ``ignore_uids`` (e.g. the
    observing robot itself) does not occlude."""
    client = world.client
    ignore = {int(u) for u in ignore_uids}

    def occluded(a: Sequence[float], b: Sequence[float]) -> bool:
        start, end = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        for _ in range(4):  # past at most a few hits on ignored bodies
            hit = client.rayTest(start.tolist(), end.tolist())[0]
            if int(hit[0]) < 0:
                return False
            if int(hit[0]) not in ignore:
                return True
            # go on from just past the ignored body's surface
            frac = float(hit[2])
            start = start + (end - start) * min(1.0, frac + 1e-3)
        return False

    return occluded


# -- calibration -----------------------------------------------------------------------------
@dataclass(frozen=True)
class FitBin:
    """One distance bin of :func:`fit_observation_model`: centre (m), fixes, RMS errors
    (m, m, rad)."""

    distance_m: float
    n: int
    rms_along_m: float
    rms_across_m: float
    rms_theta_rad: float


def _fit_line(x: FloatArray, y: FloatArray, w: FloatArray) -> tuple[float, float]:
    """Weighted least squares ``y = a + b x`` with ``a, b >= 0``."""
    a_mat = np.column_stack([np.ones_like(x), x]) * np.sqrt(w)[:, None]
    sol, *_ = np.linalg.lstsq(a_mat, y * np.sqrt(w), rcond=None)
    a, b = float(sol[0]), float(sol[1])
    if b < 0:
        return float(np.average(y, weights=w)), 0.0
    if a < 0:
        return 0.0, float(np.sum(w * x * y) / np.sum(w * x * x))
    return a, b


def fit_observation_model(
    distance_m: Sequence[float],
    along_m: Sequence[float],
    across_m: Sequence[float],
    theta_rad: Sequence[float],
    *,
    detected: int,
    visible: int,
    focal_px: float,
    bin_m: float = 0.5,
    outlier_theta_rad: float = math.radians(20.0),
    base: MarkerObservationModel | None = None,
) -> tuple[MarkerObservationModel, list[FitBin], int]:
    """Fit :class:`MarkerObservationModel`'s noise and ``p_detect`` to rendered fixes.

    Args:
        distance_m, along_m, across_m, theta_rad: per fix, the camera-to-marker distance and
            the fix's error along / across the horizontal line of sight and in heading.
        detected, visible: markers the detector found among those the geometric model
            calls visible, and how many it called visible.
        focal_px: the rendered camera's focal length (the fit is scaled to
            ``reference_focal_px``).
        bin_m: width of the distance bins.
        outlier_theta_rad: fixes with a larger heading error (a flipped IPPE solution the
            localiser's gate drops) are left out of the noise fit and counted.
        base: the model whose visibility parameters are kept.

    Returns:
        the model, the per-bin RMS table, and the number of outliers left out.

    Raises:
        ConfigError: fewer than two populated distance bins.
    """
    d = np.asarray(distance_m, dtype=np.float64)
    ea = np.asarray(along_m, dtype=np.float64)
    ec = np.asarray(across_m, dtype=np.float64)
    et = np.asarray(theta_rad, dtype=np.float64)
    keep = np.abs(et) <= outlier_theta_rad
    outliers = int(np.count_nonzero(~keep))
    d, ea, ec, et = d[keep], ea[keep], ec[keep], et[keep]
    bins: list[FitBin] = []
    if len(d):
        idx = np.floor(d / bin_m).astype(int)
        for k in np.unique(idx):
            sel = idx == k
            if np.count_nonzero(sel) < 5:
                continue
            bins.append(
                FitBin(
                    float(np.mean(d[sel])),
                    int(np.count_nonzero(sel)),
                    float(np.sqrt(np.mean(ea[sel] ** 2))),
                    float(np.sqrt(np.mean(ec[sel] ** 2))),
                    float(np.sqrt(np.mean(et[sel] ** 2))),
                )
            )
    if len(bins) < 2:
        raise ConfigError("need fixes in at least two distance bins (5 or more each)")
    dc = np.array([b.distance_m for b in bins])
    w = np.array([float(b.n) for b in bins])
    g = focal_px / (base or MarkerObservationModel()).reference_focal_px
    a0, a2 = _fit_line(dc**2, np.array([b.rms_along_m for b in bins]), w)
    c0, c2 = _fit_line(dc**2, np.array([b.rms_across_m for b in bins]), w)
    t0, t1 = _fit_line(dc, np.array([b.rms_theta_rad for b in bins]), w)
    model = replace(
        base or MarkerObservationModel(),
        along0_m=a0,
        along_per_m2=a2 * g,
        across0_m=c0,
        across_per_m2=c2 * g,
        theta0_rad=t0,
        theta_per_m=t1 * g,
        p_detect=detected / visible if visible else 1.0,
    )
    return model, bins, outliers


def fix_errors(
    fix: MarkerFix, truth: Pose2D, camera_xy: tuple[float, float], marker_xy: tuple[float, float]
) -> tuple[float, float, float]:
    """A fix's error ``(along, across, theta)``: position error along and across the
    horizontal line of sight from ``camera_xy`` to ``marker_xy`` (m), heading error (rad)."""
    los = math.atan2(marker_xy[1] - camera_xy[1], marker_xy[0] - camera_xy[0])
    ex, ey = fix.pose.x_m - truth.x_m, fix.pose.y_m - truth.y_m
    c, s = math.cos(los), math.sin(los)
    return c * ex + s * ey, -s * ex + c * ey, wrap_angle(fix.pose.theta_rad - truth.theta_rad)
