"""A simulated colour camera: PyBullet's renderer through a pinhole model, sampled in sim time.

:class:`SimCamera` renders the world with ``getCameraImage`` on the renderer the world
pinned at construction (EGL when present, TinyRenderer otherwise), from a
:class:`~hwbridge.sim.world.Mount`, and returns :class:`~hwbridge.types.Image` frames
(``bgr8``, OpenCV layout) stamped with sim time.

Sampling: sample ``k`` is due at the first physics step whose time is ``>= k / rate_hz``
(:class:`~hwbridge.sim.world.Periodic`; a post-step hook only records that a sample fell due,
which costs nothing). In ``"lazy"`` mode (the default) the frame is rendered when
:meth:`SimCamera.latest` is first called after a sample fell due, at most once per sample,
and stamped with the sample's time; a world nobody looks at renders nothing. Its one
approximation: the image shows the world as it is at the call, which is up to one sample
period (plus less than one physics step) newer than the stamp when the caller polls between
samples; a behaviour ticked at the camera rate, or at a divisor of it, on the same step grid
sees exactly the sampled instant. ``"eager"`` mode renders in the post-step hook at every
sample: exact, and costs one render per sample whether or not anyone reads it.

Frames: camera frame x forward (optical axis), y left, z up (REP-103 body convention for the
mount), converted to OpenGL's eye space for the view matrix; square pixels; the projection
comes from the horizontal field of view and the aspect ratio. Row 0 of the image is the top.

Lighting: one directional light, ``light_direction`` (a world-frame vector pointing at the
light), by default straight overhead, as ceiling lights are: a vertical light shades a
person the same whichever way they face, so every camera sees a face under the same light
(paper 1's premise) and no layout favours one direction. PyBullet's own default light (pass
``light_direction=None``) comes from one side and skews the face-score curve. With EGL the
ambient/diffuse/specular coefficients are ignored; the direction is honoured by both
renderers. EGL draws shadows (its shadow map is ready from the third frame after the
world's set-up; each world's first render here is preceded by two discarded warm-up frames
so that every returned frame is the same as the next one of the same scene).

Optics: an optional Gaussian point-spread function (``blur_sigma_px``) softens the aliased
render the way a real lens, pixel aperture and demosaicing do (the Husky's Kinect uses it).

Not modelled: lens distortion and vignetting, exposure, auto gain and white balance, sensor
noise, motion blur, rolling shutter, capture latency and transport delay, compression,
dropped frames, depth of field, light other than one directional light plus ambient
(no point lights, no inter-reflection, no specular highlights under EGL).
"""

from __future__ import annotations

import math
import threading
import weakref
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import pybullet

from hwbridge.devices import Camera
from hwbridge.errors import InvalidCommand, LifecycleError
from hwbridge.sim.world import Mount, Periodic, SimWorld
from hwbridge.types import Health, HealthStatus, Image

__all__ = ["CameraIntrinsics", "SimCamera"]

Vec3 = tuple[float, float, float]

#: Default light: straight overhead (world frame, pointing at the light).
OVERHEAD_LIGHT: Vec3 = (0.0, 0.0, 1.0)

# worlds whose EGL shadow map has been warmed up (the first two frames differ)
_warmed: weakref.WeakSet[SimWorld] = weakref.WeakSet()


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in OpenCV's convention (pixel centres at integer coordinates)."""

    width: int
    height: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float

    def matrix(self) -> npt.NDArray[np.float64]:
        """The 3x3 camera matrix ``K`` (for ``cv2.solvePnP`` and friends)."""
        return np.array(
            [[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]]
        )


class SimCamera(Camera):
    """A camera on a mount, rendered by PyBullet (see the module docstring).

    Args:
        world: the world to render.
        mount: where the camera sits; its x axis is the optical axis, z is image-up.
        width, height: image size, pixels.
        hfov_rad: horizontal field of view, radians (0, pi).
        rate_hz: frame rate, sim time.
        near_m, far_m: clipping distances, metres.
        frame_id: ``Image.frame_id`` of the frames.
        mode: ``"lazy"`` (render on demand, at most once per sample) or ``"eager"``.
        light_direction: world-frame vector towards the light; ``None`` for PyBullet's
            default light.
        blur_sigma_px: standard deviation of a Gaussian point-spread function applied to
            every frame, pixels (0 = the renderer's aliased image). A real camera's optics,
            pixel aperture and demosaicing soften edges over 2-3 px; the aliased staircase
            edges of an unblurred render are not what image detectors were trained on.
    """

    def __init__(
        self,
        world: SimWorld,
        mount: Mount,
        *,
        width: int = 320,
        height: int = 240,
        hfov_rad: float = math.radians(60.0),
        rate_hz: float = 30.0,
        near_m: float = 0.05,
        far_m: float = 20.0,
        frame_id: str = "camera",
        mode: Literal["lazy", "eager"] = "lazy",
        light_direction: Vec3 | None = OVERHEAD_LIGHT,
        blur_sigma_px: float = 0.0,
    ) -> None:
        if not (isinstance(width, int) and isinstance(height, int) and width > 0 and height > 0):
            raise InvalidCommand(f"image size {width!r}x{height!r} must be positive integers")
        if not (0.0 < hfov_rad < math.pi):
            raise InvalidCommand(f"hfov_rad={hfov_rad!r} must be in (0, pi)")
        if not (0.0 < near_m < far_m and math.isfinite(far_m)):
            raise InvalidCommand(f"need 0 < near_m < far_m < inf, got {near_m!r}, {far_m!r}")
        if not (0.0 <= blur_sigma_px <= 10.0):
            raise InvalidCommand(f"blur_sigma_px={blur_sigma_px!r} must be in [0, 10]")
        if mode not in ("lazy", "eager"):
            raise InvalidCommand(f"mode must be 'lazy' or 'eager', got {mode!r}")
        self.world = world
        self.mount = mount
        self.width, self.height = width, height
        self.hfov_rad = float(hfov_rad)
        self.rate_hz = float(rate_hz)
        self.near_m, self.far_m = float(near_m), float(far_m)
        self.frame_id = frame_id
        self.mode = mode
        self.blur_sigma_px = float(blur_sigma_px)
        self._light: dict[str, Any] = {}
        if light_direction is not None:
            ld = [float(v) for v in light_direction]
            if len(ld) != 3 or not all(math.isfinite(v) for v in ld) or not any(ld):
                raise InvalidCommand(f"light_direction {light_direction!r} must be a 3-vector")
            self._light = {"lightDirection": ld}
        self._periodic = Periodic(rate_hz, start_s=world.now())
        aspect = width / height
        self.vfov_rad = 2.0 * math.atan(math.tan(0.5 * self.hfov_rad) / aspect)
        self._proj = world.client.computeProjectionMatrixFOV(
            math.degrees(self.vfov_rad), aspect, self.near_m, self.far_m
        )
        f = 0.5 * width / math.tan(0.5 * self.hfov_rad)
        self.intrinsics = CameraIntrinsics(
            width, height, f, f, 0.5 * (width - 1), 0.5 * (height - 1)
        )
        self._sample_index = -1  # index of the last sample that fell due
        self._sample_stamp = math.nan
        self._frame: Image | None = None
        self._frame_index = -1
        self._renders = 0
        self._closed = False
        world.add_post_step(self._post_step)
        world.register_stateful(self)

    # -- geometry ----------------------------------------------------------------------------
    def pose(self) -> tuple[Vec3, tuple[float, float, float, float]]:
        """World position and orientation (xyzw) of the camera frame now."""
        return self.world.mount_pose(self.mount)

    def _axes(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        pos, orn = self.pose()
        r = np.asarray(self.world.client.getMatrixFromQuaternion(orn), dtype=np.float64)
        return np.asarray(pos, dtype=np.float64), r.reshape(3, 3)

    def view_matrix(self) -> tuple[float, ...]:
        """The OpenGL view matrix (column-major, as PyBullet takes it) for the current pose."""
        pos, r = self._axes()
        forward, up = r[:, 0], r[:, 2]
        return tuple(
            self.world.client.computeViewMatrix(pos.tolist(), (pos + forward).tolist(), up.tolist())
        )

    def project(self, point_world: Vec3) -> tuple[float, float] | None:
        """Ground truth: pixel ``(u, v)`` of a world point now, or ``None`` behind the camera.

        OpenCV convention: ``u`` right, ``v`` down, the centre of pixel ``(col, row)`` at
        ``(col, row)``. Points outside the image are returned too (check the bounds).
        """
        pos, r = self._axes()
        p = r.T @ (np.asarray(point_world, dtype=np.float64) - pos)
        if p[0] <= 1e-9:
            return None
        k = self.intrinsics
        return (k.cx_px - k.fx_px * p[1] / p[0], k.cy_px - k.fy_px * p[2] / p[0])

    def distance_to(self, point_world: Vec3) -> float:
        """Distance from the camera centre to a world point, metres."""
        pos, _ = self._axes()
        return float(np.linalg.norm(np.asarray(point_world, dtype=np.float64) - pos))

    # -- rendering ---------------------------------------------------------------------------
    def render(self) -> npt.NDArray[np.uint8]:
        """Render the world now; BGR uint8 array of shape (height, width, 3).

        Raises:
            LifecycleError: the camera or its world is closed, or the world renders with
                EGL and this is not the thread that built it (its GL context is bound to
                that thread; drawing from another one has crashed the process).
        """
        self._check()
        if self.world.renderer_name == "egl" and threading.get_ident() != (
            self.world.builder_thread_id
        ):
            raise LifecycleError(
                "the EGL renderer draws only on the thread that built the world; render "
                "there, or build the world with SimWorld(renderer='tiny')"
            )
        c = self.world.client
        view = self.view_matrix()
        if self.world.renderer_name == "egl" and self.world not in _warmed:
            # the EGL plugin prints its driver strings at its first frames (C-level)
            with self.world.quiet_c_output("the EGL renderer"):
                for _ in range(2):
                    c.getCameraImage(
                        16,
                        16,
                        viewMatrix=view,
                        projectionMatrix=self._proj,
                        renderer=self.world.renderer,
                        flags=pybullet.ER_NO_SEGMENTATION_MASK,
                        **self._light,
                    )
            _warmed.add(self.world)
        out = c.getCameraImage(
            self.width,
            self.height,
            viewMatrix=view,
            projectionMatrix=self._proj,
            renderer=self.world.renderer,
            flags=pybullet.ER_NO_SEGMENTATION_MASK,
            **self._light,
        )
        rgba = np.asarray(out[2], dtype=np.uint8).reshape(self.height, self.width, 4)
        self._renders += 1
        bgr = np.ascontiguousarray(rgba[:, :, 2::-1])
        if self.blur_sigma_px > 0.0:
            import cv2

            bgr = np.asarray(cv2.GaussianBlur(bgr, (0, 0), self.blur_sigma_px), dtype=np.uint8)
        return bgr

    def _make_frame(self) -> Image:
        return Image(
            stamp_s=self._sample_stamp,
            data=self.render(),
            horizontal_fov_rad=self.hfov_rad,
            frame_id=self.frame_id,
        )

    def _post_step(self, now_s: float) -> None:
        if self._closed:
            return
        if self._periodic.due(now_s):
            self._sample_index += 1
            self._sample_stamp = now_s
            if self.mode == "eager":
                self._frame = self._make_frame()
                self._frame_index = self._sample_index

    def latest(self) -> Image | None:
        """The latest frame, or ``None`` before the first sample (i.e. before the first step).

        Raises:
            LifecycleError: the camera or its world is closed.
        """
        self._check()
        if self._sample_index < 0:
            return None
        if self._frame_index != self._sample_index and self.mode == "lazy":
            self._frame = self._make_frame()
            self._frame_index = self._sample_index
        return self._frame

    # -- device ------------------------------------------------------------------------------
    @property
    def renders(self) -> int:
        """How many images this camera has rendered."""
        return self._renders

    def health(self) -> Health:
        counters = {"renders": self._renders, "samples": self._sample_index + 1}
        if self._closed or self.world.closed:
            return Health(HealthStatus.FAULTED, counters=counters)
        if self._sample_index < 0:
            return Health(HealthStatus.STALE, counters=counters)
        return Health(
            HealthStatus.OK, age_s=self.world.now() - self._sample_stamp, counters=counters
        )

    def get_state(self) -> Any:
        return (
            self._periodic.get_state(),
            self._sample_index,
            self._sample_stamp,
            self._frame,
            self._frame_index,
        )

    def set_state(self, state: Any) -> None:
        k, self._sample_index, self._sample_stamp, frame, frame_index = state
        self._periodic.set_state(k)
        # the cached frame was rendered at or before the snapshot, for the same sample
        self._frame, self._frame_index = frame, frame_index

    def _check(self) -> None:
        if self._closed:
            raise LifecycleError("the camera is closed")
        if self.world.closed:
            raise LifecycleError("the camera's world is closed")

    def close(self) -> None:
        """Stop sampling. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self.world.remove_hook(self._post_step)
