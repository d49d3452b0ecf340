"""Paper 1's motion-based gesture recognition: optical-flow motion features + AdaBoost.MH.

Couture-Beil, Vaughan & Mori (CRV 2010), section 4, after Bayazit, Couture-Beil & Mori
("Real-time motion-based gesture recognition using the GPU", SFU) and Efros et al.'s motion
descriptor:

1. dense optical flow per frame (here OpenCV's Farneback, :class:`FarnebackParams`), on the
   frame downscaled to ``flow_width_px`` (160 px by default: the features do not depend on
   the camera's resolution, and the 30 x 40 output needs no more; 320 px costs 4x the
   time, measured in ``benchmarks/gesture_adaboost.py``);
2. each flow vector normalised to ``f / (|f| + eps)`` (``eps = 0.5`` px, the value of the
   motion descriptor written "in the style of Alex Couture-Beil" in ``AutonomyLab/husky``,
   ``periodic_gestures``), then split into the half-wave-rectified channels
   ``Fx+, Fx-, Fy+, Fy-``;
3. each channel box-filtered (3x3, radius 1, as in that descriptor) against small
   translations;
4. summed over the last ``k`` frames (paper: ``k`` = the camera's frame rate, one second),
   divided by ``k`` so features are mean rectified flow per frame;
5. cropped to a user-centric rectangle placed from the tracked face (:class:`UserRect`) and
   resized to 30 x 40 (rows x columns) per channel; the four channels flattened into one
   vector of 4800 features (channel-major);
6. classified with AdaBoost.MH (:mod:`hwbridge.perception.adaboost`) into ``wave_left``,
   ``wave_right`` and ``none`` with a high threshold on the winner's probability, below
   which the answer is ``none`` (the paper's "high classification threshold" for precision).

The history must be cleared whenever the robot is not selected (:meth:`MotionFeatures.reset`;
the paper's own fix for its 3 errors in 77: a newly selected robot classified a wave meant
for the previous one from its stored history).

Sides are the user's own: ``wave_left`` = the user's left hand (paper 1: the red zone),
which a camera facing the user sees on the right of its image.

Not modelled: camera ego-motion (the paper's robots stand still while being commanded; a
moving camera floods every channel), more than one user in the rectangle.
"""

from __future__ import annotations

import importlib.resources
import logging
import math
import os
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from hwbridge.errors import InvalidCommand
from hwbridge.perception.adaboost import AdaBoostMH
from hwbridge.perception.face_tracker import TrackedFace
from hwbridge.perception.onset import OnsetGate
from hwbridge.types import Image

__all__ = [
    "GESTURE_CLASSES",
    "NONE",
    "WAVE_LEFT",
    "WAVE_RIGHT",
    "FarnebackParams",
    "GestureClassifier",
    "GestureDecision",
    "GestureRecognizer",
    "MotionFeatureParams",
    "MotionFeatures",
    "UserRect",
    "default_model_path",
    "rectified_channels",
]

_log = logging.getLogger(__name__)

WAVE_LEFT = "wave_left"
WAVE_RIGHT = "wave_right"
NONE = "none"
#: Class names, in the model's column order.
GESTURE_CLASSES: tuple[str, str, str] = (WAVE_LEFT, WAVE_RIGHT, NONE)

FaceBox = tuple[float, float, float, float]

_DEFAULT_GATE = OnsetGate()


@dataclass(frozen=True)
class FarnebackParams:
    """``cv2.calcOpticalFlowFarneback`` arguments.

    Defaults are the values of OpenCV's dense optical flow tutorial and ``samples/python/
    opt_flow.py`` (pyramid scale 0.5, 3 levels, 15 px window, 3 iterations, polynomial
    neighbourhood 5 with sigma 1.2).
    """

    pyr_scale: float = 0.5
    levels: int = 3
    winsize: int = 15
    iterations: int = 3
    poly_n: int = 5
    poly_sigma: float = 1.2
    flags: int = 0


@dataclass(frozen=True)
class UserRect:
    """The user-centric rectangle, in face sizes (the tracked face box's side) from the
    face centre: ``left``/``right`` along the image's u axis, ``up``/``down`` along v.

    Paper 1 says only that face detection places a normalised, user-centric view resized to
    30x40; the rectangle's size is not published. Ours covers where a waving hand goes: the
    sim person's hand sweeps up to ~4.9 face sizes beside the face centre at face height,
    and the arm reaches down to the shoulder, so 5 face sizes either side, 2 above and 5.5
    below: 10 x 7.5 face sizes, the 40:30 aspect of the output (square cells).
    """

    left: float = 5.0
    right: float = 5.0
    up: float = 2.0
    down: float = 5.5


@dataclass(frozen=True)
class MotionFeatureParams:
    """Everything that defines the feature vector (saved with a model; a model refuses
    features made with different parameters).

    Attributes:
        flow_width_px: frames are resized to this width before the flow (aspect kept).
        farneback: optical-flow settings.
        normalize_eps_px: ``f / (|f| + eps)``; ``0`` disables the normalisation.
        box_radius_px: box filter radius (3x3 = 1); ``0`` disables it.
        window_frames: ``k``; ``None`` = the camera's frame rate (one second, the paper).
        rect: the user-centric rectangle.
        out_rows, out_cols: size of each channel after the crop (paper: 30 x 40).
    """

    flow_width_px: int = 160
    farneback: FarnebackParams = field(default_factory=FarnebackParams)
    normalize_eps_px: float = 0.5
    box_radius_px: int = 1
    window_frames: int | None = None
    rect: UserRect = field(default_factory=UserRect)
    out_rows: int = 30
    out_cols: int = 40

    def __post_init__(self) -> None:
        if self.flow_width_px < 32:
            raise InvalidCommand(f"flow_width_px {self.flow_width_px!r} must be >= 32")
        if self.window_frames is not None and self.window_frames < 1:
            raise InvalidCommand(f"window_frames {self.window_frames!r} must be >= 1")
        if self.normalize_eps_px < 0 or self.box_radius_px < 0:
            raise InvalidCommand("normalize_eps_px and box_radius_px must be >= 0")
        if self.out_rows < 1 or self.out_cols < 1:
            raise InvalidCommand("out_rows and out_cols must be >= 1")

    @property
    def n_features(self) -> int:
        """Length of the feature vector (4 channels x rows x cols)."""
        return 4 * self.out_rows * self.out_cols

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form (``window_frames`` excluded: a model records its own ``k``)."""
        d = asdict(self)
        d.pop("window_frames")
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], window_frames: int | None = None) -> MotionFeatureParams:
        """Inverse of :meth:`as_dict`."""
        d = dict(d)
        return cls(
            farneback=FarnebackParams(**d.pop("farneback")),
            rect=UserRect(**d.pop("rect")),
            window_frames=window_frames,
            **d,
        )


def rectified_channels(
    flow: npt.NDArray[np.float32], eps_px: float = 0.5, box_radius_px: int = 1
) -> npt.NDArray[np.float32]:
    """``(h, w, 2)`` flow -> ``(h, w, 4)`` channels ``Fx+, Fx-, Fy+, Fy-`` (steps 2-3).

    Args:
        flow: per-pixel ``(dx, dy)``, pixels per frame (``dy`` positive down).
        eps_px: normalisation ``f / (|f| + eps)``; 0 = none.
        box_radius_px: box filter radius; 0 = none.
    """
    f = np.asarray(flow, dtype=np.float32)
    if f.ndim != 3 or f.shape[2] != 2:
        raise InvalidCommand(f"expected (h, w, 2) flow, got shape {f.shape}")
    if eps_px > 0:
        f = f / (np.sqrt(f[..., 0] ** 2 + f[..., 1] ** 2)[..., None] + np.float32(eps_px))
    fx, fy = f[..., 0], f[..., 1]
    ch = np.stack(
        [np.maximum(fx, 0), np.maximum(-fx, 0), np.maximum(fy, 0), np.maximum(-fy, 0)], axis=-1
    ).astype(np.float32)
    if box_radius_px > 0:
        k = 2 * box_radius_px + 1
        ch = np.asarray(cv2.blur(ch, (k, k), borderType=cv2.BORDER_REFLECT), dtype=np.float32)
    return ch


def _box_of(face: TrackedFace | FaceBox) -> FaceBox:
    if isinstance(face, TrackedFace):
        return face.box
    x, y, w, h = (float(v) for v in face)
    return x, y, w, h


class MotionFeatures:
    """Per-frame flow channels and their sum over the last ``k`` frames (steps 1-5).

    Args:
        params: feature parameters.
        fps_hz: the camera's frame rate; ``k = params.window_frames or round(fps_hz)``.
        history_frames: how many frames to keep (>= ``k``), so that :meth:`features` can
            also be asked for shorter or longer windows.

    Feed every frame to :meth:`update`; ask for :meth:`features` with the tracked face's
    box. The first frame after a reset only primes the flow.
    """

    def __init__(
        self,
        params: MotionFeatureParams | None = None,
        *,
        fps_hz: float = 30.0,
        history_frames: int | None = None,
    ) -> None:
        self.params = params or MotionFeatureParams()
        if not (fps_hz > 0 and math.isfinite(fps_hz)):
            raise InvalidCommand(f"fps_hz={fps_hz!r} must be finite and > 0")
        self.k = self.params.window_frames or max(1, round(fps_hz))
        cap = max(self.k, history_frames or self.k)
        self._cap = cap
        # running sums S_i of the channels over the frames since the reset, the last cap+1
        # of them: the sum over the last k frames is S_last - S_(last-k), O(1) in k
        self._cum: deque[npt.NDArray[np.float64]] = deque(maxlen=cap + 1)
        self._count = 0
        self._prev: npt.NDArray[np.uint8] | None = None
        self._image_width = 0
        self.frames = 0

    @property
    def history_frames(self) -> int:
        """Capacity of the history, frames."""
        return self._cap

    @property
    def available(self) -> int:
        """Flow frames currently in the history."""
        return min(self._count, self._cap)

    def reset(self) -> None:
        """Clear the history (call whenever the robot is not selected)."""
        self._cum.clear()
        self._count = 0
        self._prev = None
        self.frames = 0

    def keep_last(self, n: int) -> None:
        """Forget all but the last ``n`` flow frames (the window restarts ``n`` frames
        back; the flow itself goes on from the last frame)."""
        n = max(0, int(n))
        while len(self._cum) > n + 1:
            self._cum.popleft()
        self._count = min(self._count, n)

    def energy(
        self, face: TrackedFace | FaceBox, *, image_width: int | None = None
    ) -> float | None:
        """The last frame's motion energy in the user rectangle: the four channels of its
        one-frame features summed per cell (rows x cols), and the 95th percentile of that
        over the cells (0 when still; a moving hand fills more than 5 % of the cells,
        while scattered flow noise does not). ``None`` before the first flow frame."""
        v = self.features(face, k=1, image_width=image_width)
        if v is None:
            return None
        p = self.params
        cells = v.reshape(4, p.out_rows * p.out_cols).sum(axis=0)
        return float(np.percentile(cells, 95.0))

    def _grey(self, data: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
        g = cv2.cvtColor(data, cv2.COLOR_BGR2GRAY) if data.ndim == 3 else data
        w = self.params.flow_width_px
        if g.shape[1] != w:
            h = max(1, round(g.shape[0] * w / g.shape[1]))
            interp = cv2.INTER_AREA if g.shape[1] > w else cv2.INTER_LINEAR
            g = cv2.resize(g, (w, h), interpolation=interp)
        return np.ascontiguousarray(g)

    def update(self, image: Image | npt.NDArray[np.uint8]) -> None:
        """Add one frame (BGR or grey); computes the flow from the previous frame."""
        data = image.data if isinstance(image, Image) else np.asarray(image, dtype=np.uint8)
        if data.ndim not in (2, 3):
            raise InvalidCommand(f"expected an (h, w[, 3]) image, got shape {data.shape}")
        if self._prev is not None and data.shape[1] != self._image_width:
            _log.info("frame size changed: resetting the motion history")
            self.reset()
        grey = self._grey(data)
        self._image_width = data.shape[1]
        if self._prev is not None and self._prev.shape == grey.shape:
            fb = self.params.farneback
            flow = cv2.calcOpticalFlowFarneback(
                self._prev,
                grey,
                None,  # type: ignore[call-overload]
                fb.pyr_scale,
                fb.levels,
                fb.winsize,
                fb.iterations,
                fb.poly_n,
                fb.poly_sigma,
                fb.flags,
            )
            self.add_flow(np.asarray(flow, dtype=np.float32))
        self._prev = grey
        self.frames += 1

    def add_flow(self, flow: npt.NDArray[np.float32]) -> None:
        """Add one frame's flow directly (``(h, w, 2)`` at the flow resolution)."""
        p = self.params
        ch = rectified_channels(flow, p.normalize_eps_px, p.box_radius_px)
        if self._cum and self._cum[-1].shape != ch.shape:
            raise InvalidCommand(f"flow shape {flow.shape} differs from the history's")
        if not self._cum:
            self._cum.append(np.zeros(ch.shape, dtype=np.float64))
        self._cum.append(self._cum[-1] + ch)
        self._count += 1

    def features(
        self, face: TrackedFace | FaceBox, *, k: int | None = None, image_width: int | None = None
    ) -> npt.NDArray[np.float32] | None:
        """The feature vector (4800 by default) for the user whose face is ``face``.

        Args:
            face: the tracked face, or its ``(x, y, w, h)`` box in frame pixels.
            k: window length, frames (default ``self.k``; at most :attr:`history_frames`).
            image_width: width of the frames the box refers to (default: the last frame's).

        Returns ``None`` until ``k`` flow frames have been seen since the last reset.
        """
        kk = self.k if k is None else int(k)
        if not (1 <= kk <= self.history_frames):
            raise InvalidCommand(f"k={kk} must be in 1..{self.history_frames}")
        if self.available < kk:
            return None
        total = np.asarray((self._cum[-1] - self._cum[-1 - kk]) / kk, dtype=np.float32)
        width = image_width or self._image_width
        scale = self.params.flow_width_px / width if width else 1.0
        return self.crop(total, _box_of(face), scale)

    def crop(
        self, channels: npt.NDArray[np.float32], box: FaceBox, scale: float = 1.0
    ) -> npt.NDArray[np.float32]:
        """Step 5 on summed channels ``(h, w, 4)``: crop the user rectangle around the face
        box (frame pixels; ``scale`` maps them to the channels' pixels), zero outside the
        image, resize to rows x cols, flatten channel-major."""
        p = self.params
        x, y, w, h = box
        s = 0.5 * (w + h) * scale
        if not (s > 0 and math.isfinite(s)):
            raise InvalidCommand(f"face box {box!r} has no size")
        u, v = (x + 0.5 * w) * scale, (y + 0.5 * h) * scale
        r = p.rect
        x0, x1 = round(u - r.left * s), round(u + r.right * s)
        y0, y1 = round(v - r.up * s), round(v + r.down * s)
        x1, y1 = max(x1, x0 + 1), max(y1, y0 + 1)
        ih, iw = channels.shape[:2]
        out = np.zeros((y1 - y0, x1 - x0, 4), dtype=np.float32)
        sx0, sx1, sy0, sy1 = max(0, x0), min(iw, x1), max(0, y0), min(ih, y1)
        if sx1 > sx0 and sy1 > sy0:
            out[sy0 - y0 : sy1 - y0, sx0 - x0 : sx1 - x0] = channels[sy0:sy1, sx0:sx1]
        interp = cv2.INTER_AREA if out.shape[1] >= p.out_cols else cv2.INTER_LINEAR
        small = cv2.resize(out, (p.out_cols, p.out_rows), interpolation=interp)
        return np.ascontiguousarray(small.transpose(2, 0, 1)).reshape(-1).astype(np.float32)


@dataclass(frozen=True)
class GestureDecision:
    """One classification: the decided ``label`` (``none`` when rejected), the winning
    class before the threshold, its probability, and every class's probability."""

    label: str
    best: str
    probability: float
    probabilities: dict[str, float]


def default_model_path() -> Path:
    """The gesture model shipped with hwbridge (``hwbridge/perception/models/``)."""
    ref = importlib.resources.files("hwbridge.perception") / "models" / "gesture_adaboost.npz"
    return Path(str(ref))


class GestureClassifier:
    """AdaBoost.MH over motion features, with the feature parameters it was trained on.

    Args:
        model: a model whose metadata holds ``feature_params`` and ``window_frames`` (as
            written by ``hwbridge train gesture``).
        threshold: decision threshold on the winner's probability (default: the model's).
    """

    def __init__(self, model: AdaBoostMH, threshold: float | None = None) -> None:
        if set(model.classes) != set(GESTURE_CLASSES) or model.reject_class != NONE:
            raise InvalidCommand(f"not a gesture model: classes {model.classes}")
        meta = model.metadata
        if "feature_params" not in meta:
            raise InvalidCommand("the model does not record its feature parameters")
        self.model = model
        self.window_frames = int(meta.get("window_frames", 30))
        self.feature_params = MotionFeatureParams.from_dict(
            meta["feature_params"], window_frames=self.window_frames
        )
        if model.n_features != self.feature_params.n_features:
            raise InvalidCommand("model and feature parameters disagree on the feature count")
        self.threshold = model.threshold if threshold is None else float(threshold)
        if not (0.0 <= self.threshold < 1.0):
            raise InvalidCommand(f"threshold {self.threshold!r} must be in [0, 1)")

    @classmethod
    def load(
        cls, path: str | os.PathLike[str] | None = None, threshold: float | None = None
    ) -> GestureClassifier:
        """Load a model file (default: the shipped one)."""
        return cls(AdaBoostMH.load(path or default_model_path()), threshold)

    def decide(self, features: npt.ArrayLike) -> GestureDecision:
        """Classify one feature vector."""
        p = self.model.predict_proba(features)[0]
        i = int(np.argmax(p))
        best = self.model.classes[i]
        label = best if p[i] >= self.threshold else NONE
        probs = {c: float(v) for c, v in zip(self.model.classes, p, strict=True)}
        return GestureDecision(label, best, float(p[i]), probs)


class GestureRecognizer:
    """Motion features + classifier, frame by frame, for a selected robot.

    ``update(frame, face)`` every frame while selected (``face`` = the tracked user's face,
    or ``None`` when there is none: the frame still feeds the flow history);
    :meth:`reset` whenever the robot is not selected.

    With an ``onset_gate`` (the default, :class:`~hwbridge.perception.onset.OnsetGate`) no
    decision is made after a reset until the user's arm has been seen at rest (the
    rectangle's per-frame :meth:`MotionFeatures.energy` below ``rest_energy``) for
    ``rest_s``; the decision window then starts at that rest, so a wave in progress when
    the robot began listening is never classified. ``onset_gate=None`` decides as soon as
    the window is full (the behaviour before the gate).
    """

    def __init__(
        self,
        classifier: GestureClassifier | None = None,
        *,
        fps_hz: float = 30.0,
        onset_gate: OnsetGate | None = _DEFAULT_GATE,
    ):
        self.classifier = classifier or GestureClassifier.load()
        self.features = MotionFeatures(self.classifier.feature_params, fps_hz=fps_hz)
        self.onset_gate = onset_gate
        self._rest_frames = 0 if onset_gate is None else onset_gate.rest_frames(fps_hz)
        self._quiet = 0
        self._armed = onset_gate is None

    @property
    def armed(self) -> bool:
        """The arm has been seen at rest since the last reset (always, without a gate)."""
        return self._armed

    def reset(self) -> None:
        """Clear the flow history (and, with a gate, wait for the arm at rest again)."""
        self.features.reset()
        self._quiet = 0
        self._armed = self.onset_gate is None

    def update(
        self, image: Image | npt.NDArray[np.uint8], face: TrackedFace | FaceBox | None
    ) -> GestureDecision | None:
        """Add a frame; a decision once armed, the window is full and a face is known."""
        self.features.update(image)
        if not self._armed:
            gate = self.onset_gate
            assert gate is not None
            e = None if face is None else self.features.energy(face)
            if e is None:  # no face (rest unseen) or no flow yet
                self._quiet = 0
                return None
            self._quiet = self._quiet + 1 if e < gate.rest_energy else 0
            if self._quiet < self._rest_frames:
                return None
            self._armed = True
            self.features.keep_last(self._quiet)  # the window starts at the rest
        if face is None:
            return None
        v = self.features.features(face, k=self.classifier.window_frames)
        return None if v is None else self.classifier.decide(v)
