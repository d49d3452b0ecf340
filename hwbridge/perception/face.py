"""Paper 1's face score: OpenCV's frontal-face Haar cascade, neighbour count of the best face.

Couture-Beil, Vaughan & Mori (CRV 2010), section 3.2: the frontal-face detector clusters many
overlapping sub-windows around a face seen head-on and fewer around a turned one; the
number of sub-windows in a face's cluster is its *score*, and the robot the user looks at
sees the highest score. OpenCV returns that count from
``CascadeClassifier.detectMultiScale2`` (``numDetections``: raw hits merged into each
rectangle by ``groupRectangles``; a cluster is kept when its count exceeds
``minNeighbors``, so ``minNeighbors`` must be >= 1 or every count is 1).

:class:`HaarFaceDetector` runs the cascade on one frame; :class:`FaceScorer` adds the Kalman
face tracker of :mod:`hwbridge.perception.face_tracker`, so that the score reported for a
frame is that of the *tracked* user's face, not of whatever cluster happens to be largest in
that frame (a poster, a pattern in a wall, a one-frame false alarm). While it tracks the
user's face it searches only around it (:meth:`HaarFaceDetector.detect_region`, on
:mod:`hwbridge.perception.haar_scan`), which gives that face the whole frame's count.

Parameters and their sources are in :class:`HaarFaceParams`. Requires OpenCV 4.x
(``opencv-python(-headless)<5``): OpenCV 5 moved the cascade classifier to contrib and ships
no cascade files.
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from hwbridge.errors import BackendNotAvailable, InvalidCommand
from hwbridge.perception.face_tracker import FaceTracker, FaceTrackerParams, TrackedFace
from hwbridge.perception.haar_scan import LevelCoverage, PyramidLevel, pyramid_levels, scan_rows
from hwbridge.types import Image

__all__ = [
    "FaceDetection",
    "FaceObservation",
    "FaceRegion",
    "FaceScorer",
    "FaceSearch",
    "HaarFaceDetector",
    "HaarFaceParams",
    "cascade_path",
]

_log = logging.getLogger(__name__)

#: A tracked face smaller than this many cascade windows may have small-face windows in
#: its cluster (Haar fires at sizes within ~20 % of the face's), so its rows are searched
#: by the small-face pass; a larger one needs the frame pass only.
_SMALL_TRACK_FACTOR = 1.5


@dataclass(frozen=True)
class HaarFaceParams:
    """Haar cascade settings (``detectMultiScale2`` arguments) and image preparation.

    Defaults and sources:

    * ``cascade = "haarcascade_frontalface_default.xml"``: paper 1 used "the pretrained
      frontal face Haar classifier supplied with OpenCV"; the default cascade is the one
      ``AutonomyLab/autonomy_hri`` (``autonomy_human``, which cites paper 1 for its face
      score) runs on its Axis-camera launch. A bare name is looked up in
      ``cv2.data.haarcascades``; a path is used as is.
    * ``scale_factor = 1.1``: OpenCV's default for ``detectMultiScale``. More scales per
      octave give more sub-windows per face, i.e. a finer score (``autonomy_human`` used 1.2:
      faster, coarser).
    * ``min_neighbors = 3``: OpenCV's default. Clusters of 3 or fewer raw hits are dropped
      (they are mostly false alarms, and such a face scores too low to win an election).
      Must be >= 1: with 0 OpenCV skips the grouping and every count is 1.
    * ``min_size_px = (12, 12)``, ``max_size_px = None``: smallest and largest face box
      searched, frame pixels (``None`` = no upper bound). The cascade's own 24x24 window
      bounds the first pass; faces from 12 px are reached by the small-face pass below
      (``small_face_upscale`` 2); with that pass off, ~24 px is the real lower bound.
    * ``equalize_histogram = False``: the paper does not say; equalisation changes the
      counts, so it is off by default and available for dim scenes.
    * ``detect_width_px = None``: run the cascade on the frame as is; a number downscales
      wider frames to that width first (faster, and faces shrink with it).
    * ``small_face_upscale = 2.0``: a second cascade pass for faces below the cascade's
      window (24 px): rows of the frame are upscaled by this factor (bilinear) and searched
      with windows of 24 px up to just under ``24 * upscale`` px, i.e. faces of 12 to 24 px
      in the frame (a face of 0.14 m on the Create's 640x480, 60 deg laptop camera is
      24 px at ~3.2 m and 12 px at ~6.4 m). Those windows are exactly the sizes the first
      pass cannot reach, and OpenCV steps them at the same density (in frame pixels) as a
      24 px-window cascade would step them natively (it steps 2 px while a window is at
      most twice the cascade's size), so the raw hits of both passes are grouped together
      (``cv2.groupRectangles``, ``minNeighbors``, eps 0.2: what ``detectMultiScale2``
      does) and a face's score stays one neighbour count that falls smoothly with
      distance, not a separate scale. ``None`` turns the pass off (the cascade alone,
      bit-identical to the plain ``detectMultiScale2`` call).
    * ``small_face_band_v = (0.45, 0.95)``: the rows (fractions of the frame height, top
      to bottom) the small-face pass always searches: where the faces of standing adults
      (1.5 to 2.0 m) 3 to 6 m away fall on the Create's laptop camera (0.30 m up, tilted
      30 deg up: rows 0.52-0.93 of the frame, face boxes included), and the middle rows
      of a level camera at head height. Far faces are never near the
      top or bottom of such a frame; ``(0.0, 1.0)`` searches the whole frame (about
      twice the cost), ``None`` only the rows around tracked faces.
    * ``small_face_track_margin = 2.5``: :class:`FaceScorer` also searches, with the same
      pass, the rows within this many face sizes of each tracked face that is small
      enough for the pass (predicted to the frame's stamp by the tracker), so a far face
      stays scored when it leaves the band.
    * ``roi_margin_faces = 2.0``, ``roi_size_ratio = 3.0``, ``full_search_every = 10``:
      while the user's face is tracked and was detected in the previous frame,
      :class:`FaceScorer` searches only the rows within ``roi_margin_faces`` face sizes of
      the face predicted by the tracker, with windows from ``1 / roi_size_ratio`` to
      ``roi_size_ratio`` times its size (both passes), and the whole frame every
      ``full_search_every``-th frame, when the track is lost, and whenever a cluster of
      the region could have members outside it (:meth:`HaarFaceDetector.detect_region`).
      The region's raw hits are the whole search's, window for window
      (:mod:`hwbridge.perception.haar_scan`), so the tracked face's neighbour count is
      the same as the whole frame's; what the region does not see are other faces and
      false alarms away from the user, which only feed the tracker's other candidates.
      ``full_search_every = 1`` searches every frame whole.
    """

    cascade: str = "haarcascade_frontalface_default.xml"
    scale_factor: float = 1.1
    min_neighbors: int = 3
    min_size_px: tuple[int, int] = (12, 12)
    max_size_px: tuple[int, int] | None = None
    equalize_histogram: bool = False
    detect_width_px: int | None = None
    small_face_upscale: float | None = 2.0
    small_face_band_v: tuple[float, float] | None = (0.45, 0.95)
    small_face_track_margin: float = 2.5
    roi_margin_faces: float = 2.0
    roi_size_ratio: float = 3.0
    full_search_every: int = 10

    def __post_init__(self) -> None:
        if not (self.scale_factor > 1.0):
            raise InvalidCommand(f"scale_factor {self.scale_factor!r} must be > 1")
        if self.min_neighbors < 1:
            raise InvalidCommand(
                f"min_neighbors {self.min_neighbors!r} must be >= 1 (0 makes every score 1)"
            )
        if min(self.min_size_px) < 1:
            raise InvalidCommand(f"min_size_px {self.min_size_px!r} must be positive")
        if self.detect_width_px is not None and self.detect_width_px < 32:
            raise InvalidCommand(f"detect_width_px {self.detect_width_px!r} must be >= 32")
        up = self.small_face_upscale
        if up is not None and not (1.0 < up <= 4.0):
            raise InvalidCommand(f"small_face_upscale {up!r} must be in (1, 4] or None")
        band = self.small_face_band_v
        if band is not None and not (0.0 <= band[0] < band[1] <= 1.0):
            raise InvalidCommand(f"small_face_band_v {band!r} must be 0 <= top < bottom <= 1")
        if not (self.small_face_track_margin >= 0.0):
            raise InvalidCommand(
                f"small_face_track_margin {self.small_face_track_margin!r} must be >= 0"
            )
        if not (self.roi_margin_faces >= 1.0 and self.roi_size_ratio >= 1.5):
            raise InvalidCommand(
                f"roi_margin_faces {self.roi_margin_faces!r} must be >= 1 and "
                f"roi_size_ratio {self.roi_size_ratio!r} >= 1.5"
            )
        if self.full_search_every < 1:
            raise InvalidCommand(f"full_search_every {self.full_search_every!r} must be >= 1")


@dataclass(frozen=True)
class FaceDetection:
    """One Haar cluster: box in image pixels (top-left ``x, y``, size ``w, h``) and its
    neighbour count (the paper's score)."""

    x: float
    y: float
    w: float
    h: float
    neighbors: int

    @property
    def center(self) -> tuple[float, float]:
        """Box centre ``(u, v)``, pixels."""
        return self.x + 0.5 * self.w, self.y + 0.5 * self.h

    @property
    def size(self) -> float:
        """Box side (mean of width and height), pixels."""
        return 0.5 * (self.w + self.h)


@dataclass(frozen=True)
class FaceRegion:
    """Where a face is expected in a frame: centre ``(u, v)`` and side, frame pixels (the
    tracker's prediction); :meth:`HaarFaceDetector.detect_region` searches around it."""

    u_px: float
    v_px: float
    size_px: float


def cascade_path(name: str) -> Path:
    """Path of a cascade file: ``name`` itself when it exists, else OpenCV's bundled one.

    Raises:
        BackendNotAvailable: the file is not found (OpenCV 5 wheels ship none).
    """
    p = Path(name)
    if p.is_file():
        return p
    data = getattr(cv2, "data", None)
    base = getattr(data, "haarcascades", None)
    if base is not None and (Path(base) / name).is_file():
        return Path(base) / name
    raise BackendNotAvailable(
        f"Haar cascade {name!r} not found (OpenCV {cv2.__version__}); install "
        "opencv-python-headless<5, whose wheels ship cv2.data.haarcascades"
    )


@functools.lru_cache(maxsize=8)
def _cascade_file(name: str) -> str:
    return str(cascade_path(name))


class HaarFaceDetector:
    """The frontal-face cascade on single frames.

    One instance is not safe to share between threads (OpenCV's classifier is not);
    create one per thread.

    Raises:
        BackendNotAvailable: OpenCV has no ``CascadeClassifier`` or the cascade is missing.
    """

    def __init__(self, params: HaarFaceParams | None = None) -> None:
        self.params = params or HaarFaceParams()
        if not hasattr(cv2, "CascadeClassifier"):
            raise BackendNotAvailable(
                f"OpenCV {cv2.__version__} has no CascadeClassifier (OpenCV 5 moved it to "
                "contrib); install opencv-python-headless<5"
            )
        path = _cascade_file(self.params.cascade)
        self._cascade = cv2.CascadeClassifier(path)
        if self._cascade.empty():
            raise BackendNotAvailable(f"OpenCV could not load the cascade {path}")

    @property
    def window_px(self) -> tuple[int, int]:
        """The cascade's own (smallest) window, pixels: ``(width, height)``."""
        w, h = self._cascade.getOriginalWindowSize()
        return int(w), int(h)

    def small_face_limit_px(self, frame_width_px: int) -> float:
        """Side (frame pixels) below which faces need the small-face pass; 0 when it is off.

        The cascade's window, times the downscale of ``detect_width_px`` for a frame this
        wide.
        """
        p = self.params
        if p.small_face_upscale is None:
            return 0.0
        scale = 1.0
        if p.detect_width_px is not None and frame_width_px > p.detect_width_px:
            scale = frame_width_px / p.detect_width_px
        return float(self.window_px[0]) * scale

    def detect(
        self,
        image: Image | npt.NDArray[np.uint8],
        small_face_rows: Sequence[tuple[float, float]] = (),
        band: bool = True,
    ) -> list[FaceDetection]:
        """Faces in a BGR or grey frame, best (most neighbours) first.

        Args:
            image: the frame.
            small_face_rows: extra row intervals ``(top, bottom)`` (frame pixels) for the
                small-face pass, besides :attr:`HaarFaceParams.small_face_band_v` (ignored
                when the pass is off).
            band: search :attr:`HaarFaceParams.small_face_band_v`; ``False``: only
                ``small_face_rows``.
        """
        grey, scale = self._grey(image)
        p = self.params
        max_size = p.max_size_px if p.max_size_px is not None else (0, 0)
        if p.small_face_upscale is None:
            rects, counts = self._cascade.detectMultiScale2(
                grey,
                scaleFactor=p.scale_factor,
                minNeighbors=p.min_neighbors,
                minSize=p.min_size_px,
                maxSize=max_size,
            )
        else:
            rects, counts = self._two_pass(
                grey, [(a / scale, b / scale) for a, b in small_face_rows], band
            )
        return self._detections(rects, counts, scale)

    @staticmethod
    def _detections(
        rects: Sequence[Sequence[int]], counts: Sequence[int], scale: float
    ) -> list[FaceDetection]:
        out = [
            FaceDetection(
                float(x) * scale, float(y) * scale, float(w) * scale, float(h) * scale, int(n)
            )
            for (x, y, w, h), n in zip(rects, counts, strict=True)
        ]
        out.sort(key=lambda d: -d.neighbors)
        return out

    def _grey(self, image: Image | npt.NDArray[np.uint8]) -> tuple[npt.NDArray[np.uint8], float]:
        """The image the cascade searches and its downscale (frame pixels per its pixel)."""
        data = image.data if isinstance(image, Image) else np.asarray(image)
        if data.ndim == 3:
            grey = cv2.cvtColor(data, cv2.COLOR_BGR2GRAY)
        elif data.ndim == 2:
            grey = data
        else:
            raise InvalidCommand(f"expected an (h, w[, 3]) image, got shape {data.shape}")
        p = self.params
        scale = 1.0
        if p.detect_width_px is not None and grey.shape[1] > p.detect_width_px:
            scale = grey.shape[1] / p.detect_width_px
            size = (p.detect_width_px, round(grey.shape[0] / scale))
            grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
        if p.equalize_histogram:
            grey = cv2.equalizeHist(grey)
        return np.asarray(grey, dtype=np.uint8), scale

    @functools.lru_cache(maxsize=16)  # noqa: B019 (one detector per scorer, few sizes)
    def _levels(
        self, size: tuple[int, int], min_size: tuple[int, int], max_size: tuple[int, int] | None
    ) -> list[PyramidLevel]:
        return pyramid_levels(size, self.window_px, self.params.scale_factor, min_size, max_size)

    def detect_region(
        self,
        image: Image | npt.NDArray[np.uint8],
        region: FaceRegion,
        small_face_rows: Sequence[tuple[float, float]] = (),
        band: bool = True,
    ) -> list[FaceDetection] | None:
        """:meth:`detect`'s clusters near ``region``, searching only around it; ``None``
        when a cluster there could have raw hits outside the searched part.

        The searched part: the rows within :attr:`HaarFaceParams.roi_margin_faces` region
        sizes of its centre, windows from ``1 / roi_size_ratio`` to ``roi_size_ratio``
        times its size, in both passes (the small-face pass on the strips :meth:`detect`
        would search with the same arguments). Its raw hits are exactly :meth:`detect`'s
        there (:func:`~hwbridge.perception.haar_scan.scan_rows`). A cluster of
        ``cv2.groupRectangles`` (eps 0.2) takes a raw hit only if it is within 0.2 of a
        member's size of that member in position and size; so a cluster is the same as
        :meth:`detect`'s when every such neighbourhood of its members was searched. That is
        checked for every cluster with more than ``min_neighbors`` hits and for every
        cluster centred within 1.5 region sizes of the region's centre (the ones that could
        be the tracked face or hide it); one that fails gives ``None``. Clusters away from
        the region are not reported.
        """
        grey, scale = self._grey(image)
        p = self.params
        u, v, size = region.u_px / scale, region.v_px / scale, max(region.size_px / scale, 1.0)
        top, bottom = v - p.roi_margin_faces * size, v + p.roi_margin_faces * size
        smin, smax = size / p.roi_size_ratio, size * p.roi_size_ratio
        h, w = grey.shape
        levels = self._levels((w, h), p.min_size_px, p.max_size_px)
        raw, cover = scan_rows(self._cascade, grey, levels, top, bottom, smin, smax)
        up = p.small_face_upscale
        small = self._small_sizes() if up is not None else None
        if up is not None and small is not None:
            for s_top, s_bottom in self._strips(h, small_face_rows, band):
                if s_bottom <= top or s_top >= bottom or smin > small[1][0] / up:
                    # nothing to search here; cv2.resize's size for the strip, rounded
                    sh = round((s_bottom - s_top) * up)
                    s_levels = self._levels((round(w * up), sh), small[0], small[1])
                    strip = np.zeros((1, 1), dtype=np.uint8)
                    s_raw, s_cover = scan_rows(self._cascade, strip, s_levels, 0, -1)
                else:
                    strip = np.asarray(
                        cv2.resize(
                            grey[s_top:s_bottom], None, fx=up, fy=up, interpolation=cv2.INTER_LINEAR
                        ),
                        dtype=np.uint8,
                    )
                    s_levels = self._levels((strip.shape[1], strip.shape[0]), small[0], small[1])
                    s_raw, s_cover = scan_rows(
                        self._cascade,
                        strip,
                        s_levels,
                        (top - s_top) * up,
                        (bottom - s_top) * up,
                        smin * up,
                        smax * up,
                    )
                raw.extend(
                    [round(x / up), round(y / up) + s_top, round(ww / up), round(hh / up)]
                    for x, y, ww, hh in s_raw
                )
                cover.extend(
                    LevelCoverage(
                        c.window_px / up,
                        c.full_lo / up + s_top,
                        c.full_hi / up + s_top,
                        c.got_lo / up + s_top,
                        c.got_hi / up + s_top,
                    )
                    for c in s_cover
                )
        if not _clusters_complete(raw, cover, (u, v, size), p.min_neighbors):
            return None
        if not raw:
            return []
        rects, weights = cv2.groupRectangles(raw, p.min_neighbors, 0.2)
        return self._detections(
            [list(map(int, r)) for r in rects], [int(n) for n in weights], scale
        )

    def _small_sizes(self) -> tuple[tuple[int, int], tuple[int, int]] | None:
        """The small-face pass's window sizes ``(min, max)`` in the upscaled strips, or
        ``None`` when ``min_size_px`` leaves it nothing."""
        p = self.params
        up = float(p.small_face_upscale or 1.0)
        win_w, win_h = self.window_px
        small_max = (math.ceil(up * win_w) - 1, math.ceil(up * win_h) - 1)
        small_min = (
            max(win_w, round(p.min_size_px[0] * up)),
            max(win_h, round(p.min_size_px[1] * up)),
        )
        if small_min[0] > small_max[0] or small_min[1] > small_max[1]:
            return None
        return small_min, small_max

    def _strips(
        self, height: int, extra: Sequence[tuple[float, float]], band: bool
    ) -> list[tuple[int, int]]:
        """Disjoint row intervals ``[top, bottom)`` for the small-face pass (detection image
        pixels): the band and the extra intervals, overlapping ones merged (so no window is
        searched twice and no raw hit is counted twice)."""
        p = self.params
        spans: list[tuple[float, float]] = []
        if band and p.small_face_band_v is not None:
            spans.append((p.small_face_band_v[0] * height, p.small_face_band_v[1] * height))
        spans.extend(extra)
        win = self.window_px[1]
        out: list[tuple[int, int]] = []
        for a, b in sorted((max(0, math.floor(a)), min(height, math.ceil(b))) for a, b in spans):
            if b - a < win // 2:  # shorter than the smallest window searched
                continue
            if out and a <= out[-1][1]:
                out[-1] = (out[-1][0], max(out[-1][1], b))
            else:
                out.append((a, b))
        return out

    def _two_pass(
        self, grey: npt.NDArray[Any], extra: Sequence[tuple[float, float]], band: bool
    ) -> tuple[list[list[int]], list[int]]:
        """Raw hits of the frame pass and of the upscaled small-face pass, grouped together."""
        p = self.params
        up = float(p.small_face_upscale or 1.0)
        raw: list[list[int]] = []
        hits, _ = self._cascade.detectMultiScale2(
            grey,
            scaleFactor=p.scale_factor,
            minNeighbors=0,
            minSize=p.min_size_px,
            maxSize=p.max_size_px if p.max_size_px is not None else (0, 0),
        )
        raw.extend([int(x), int(y), int(w), int(h)] for x, y, w, h in hits)
        # windows from the cascade's size up to just under `up` times it: frame faces of
        # window/up .. window px, none of which the frame pass can reach
        small = self._small_sizes()  # None: min_size_px leaves nothing for the pass
        small_min, small_max = small if small is not None else ((0, 0), (0, 0))
        for top, bottom in self._strips(grey.shape[0], extra, band) if small else ():
            strip = cv2.resize(grey[top:bottom], None, fx=up, fy=up, interpolation=cv2.INTER_LINEAR)
            hits, _ = self._cascade.detectMultiScale2(
                strip,
                scaleFactor=p.scale_factor,
                minNeighbors=0,
                minSize=small_min,
                maxSize=small_max,
            )
            raw.extend(
                [round(x / up), round(y / up) + top, round(w / up), round(h / up)]
                for x, y, w, h in hits
            )
        if not raw:
            return [], []
        rects, weights = cv2.groupRectangles(raw, p.min_neighbors, 0.2)
        return [list(map(int, r)) for r in rects], [int(n) for n in weights]


def _clusters_complete(
    raw: Sequence[Sequence[int]],
    cover: Sequence[LevelCoverage],
    centre: tuple[float, float, float],
    min_neighbors: int,
) -> bool:
    """Whether every cluster of ``raw`` that matters (more than ``min_neighbors`` hits, or
    centred within 1.5 sizes of ``centre = (u, v, size)``) has no possible member outside the
    searched windows ``cover`` (see :meth:`HaarFaceDetector.detect_region`)."""
    if not raw:
        return True
    r = np.asarray(raw, dtype=np.float64)
    x, y, w, h = r[:, 0], r[:, 1], r[:, 2], r[:, 3]
    # OpenCV's SimilarRects(0.2), all pairs; its partition is their transitive closure
    delta = 0.2 * 0.5 * (np.minimum.outer(w, w) + np.minimum.outer(h, h))
    sim = (
        (np.abs(x[:, None] - x[None, :]) <= delta)
        & (np.abs(y[:, None] - y[None, :]) <= delta)
        & (np.abs((x + w)[:, None] - (x + w)[None, :]) <= delta)
        & (np.abs((y + h)[:, None] - (y + h)[None, :]) <= delta)
    )
    from scipy.sparse.csgraph import connected_components

    _n, labels = connected_components(sim, directed=False)
    u, v, size = centre
    need = np.zeros(len(raw), dtype=bool)
    for lab in np.unique(labels):
        m = labels == lab
        cu = float(np.mean(x[m] + 0.5 * w[m]))
        cv_ = float(np.mean(y[m] + 0.5 * h[m]))
        if int(m.sum()) > min_neighbors or max(abs(cu - u), abs(cv_ - v)) <= 1.5 * size:
            need |= m
    if not need.any():
        return True
    # a hit r similar to member c: |r.y - c.y| <= d = 0.2 min(r.w, c.w) <= 0.2 c.w and
    # |r.w - c.w| <= 2 d, i.e. c.w / 1.4 <= r.w <= 1.4 c.w (1 px for rounding)
    cw, cy = w[need], y[need]
    d = 0.2 * cw
    lo_w, hi_w = cw / 1.4 - 1, cw * 1.4 + 1
    lo_y, hi_y = cy - d - 1, cy + d + 1
    for c in cover:
        hit = (lo_w <= c.window_px) & (c.window_px <= hi_w)
        if not hit.any():
            continue
        lo = np.maximum(lo_y[hit], c.full_lo)
        hi = np.minimum(hi_y[hit], c.full_hi)
        bad = (lo <= hi) & ((lo < c.got_lo) | (hi > c.got_hi))
        if bad.any():
            return False
    return True


@dataclass(frozen=True)
class FaceObservation:
    """What :meth:`FaceScorer.update` reports for one frame.

    Attributes:
        stamp_s: the frame's stamp, seconds.
        score: the paper's face score for this frame: the neighbour count of the detection
            that updated the tracked user's face, 0 when there is no confirmed track or it
            was not detected in this frame.
        face: the tracked user's face (filtered box; coasting between detections), or
            ``None``.
        detections: every cluster the cascade found in the frame.
    """

    stamp_s: float
    score: int
    face: TrackedFace | None
    detections: tuple[FaceDetection, ...] = field(default_factory=tuple)


@dataclass(frozen=True)
class FaceSearch:
    """One frame's Haar search by :meth:`FaceScorer.search`: the clusters, whether the
    whole frame was searched, and whether that was because the region search refused."""

    detections: tuple[FaceDetection, ...]
    whole: bool
    fallback: bool


class FaceScorer:
    """Haar face score of the tracked user, frame by frame.

    Feed every camera frame to :meth:`update`; the returned :attr:`FaceObservation.score`
    is what a robot puts into paper 1's election. Call :meth:`reset` when the camera
    moves a lot (the tracker's motion model is for a person moving in a still image).
    """

    def __init__(
        self,
        params: HaarFaceParams | None = None,
        tracker_params: FaceTrackerParams | None = None,
    ) -> None:
        self.detector = HaarFaceDetector(params)
        self.tracker = FaceTracker(tracker_params)
        self._since_full = 0
        self._token = 0
        #: frames searched only around the tracked face, and frames where such a search
        #: had to be redone whole (a cluster reached the region's edge)
        self.region_frames = 0
        self.region_fallbacks = 0

    @property
    def params(self) -> HaarFaceParams:
        """The cascade parameters."""
        return self.detector.params

    def update(self, image: Image, stamp_s: float | None = None) -> FaceObservation:
        """Detect, track, and score one frame (``stamp_s`` defaults to ``image.stamp_s``)."""
        t = image.stamp_s if stamp_s is None else float(stamp_s)
        return self.commit(self.search(image, t), t)

    @property
    def state_token(self) -> int:
        """Changes whenever the tracker's state does (:meth:`commit`, :meth:`reset`): a
        :meth:`search` made at one token is what :meth:`update` would search while the
        token is unchanged."""
        return self._token

    def search(self, image: Image, stamp_s: float) -> FaceSearch:
        """This frame's Haar search as :meth:`update` makes it, without changing the
        tracker (so it may run in another thread while nobody else uses this scorer; pass
        the result to :meth:`commit`)."""
        t = float(stamp_s)
        rows, band = self.small_face_search(image, t)
        region = self.search_region(t)
        fallback = False
        if region is not None:
            found = self.detector.detect_region(image, region, rows, band)
            if found is not None:
                return FaceSearch(tuple(found), whole=False, fallback=False)
            fallback = True
        return FaceSearch(tuple(self.detector.detect(image, rows, band)), True, fallback)

    def commit(self, found: FaceSearch, stamp_s: float) -> FaceObservation:
        """Track and score a :meth:`search` of the frame stamped ``stamp_s``."""
        self._since_full = 0 if found.whole else self._since_full + 1
        self.region_frames += 0 if found.whole else 1
        self.region_fallbacks += 1 if found.fallback else 0
        return self.update_detections(found.detections, stamp_s)

    def search_region(self, stamp_s: float) -> FaceRegion | None:
        """Where this frame's search may be restricted to (the user's face predicted to
        ``stamp_s``), or ``None`` for a whole-frame search: no confirmed face, or it was
        not detected in the previous frame, or it is time for the periodic whole search
        (:attr:`HaarFaceParams.full_search_every`)."""
        if self._since_full + 1 >= self.params.full_search_every:
            return None
        prim = self.tracker.primary
        if prim is None or not prim.detected:
            return None
        pred = self.tracker.predicted_track(prim.track_id, stamp_s)
        return None if pred is None else FaceRegion(*pred)

    def small_face_search(
        self, image: Image, stamp_s: float
    ) -> tuple[list[tuple[float, float]], bool]:
        """Where the small-face pass looks in this frame: the rows around small tracked
        faces (:meth:`small_face_rows`), and whether to search the band too.

        The band is skipped while the user's face is tracked, was detected in the last
        frame and is large enough for the frame pass alone (then no small face can take
        its score: the primary track keeps it while it lives), which saves the band's
        cost (about one frame pass) at near range.
        """
        rows = self.small_face_rows(image, stamp_s)
        limit = _SMALL_TRACK_FACTOR * self.detector.small_face_limit_px(image.data.shape[1])
        prim = self.tracker.primary
        near = prim is not None and prim.detected and prim.size >= limit
        return rows, not near

    def small_face_rows(self, image: Image, stamp_s: float) -> list[tuple[float, float]]:
        """Row intervals ``(top, bottom)`` (frame pixels) around the tracked faces small
        enough for the detector's small-face pass, predicted to ``stamp_s``
        (:attr:`HaarFaceParams.small_face_track_margin` face sizes above and below)."""
        limit = _SMALL_TRACK_FACTOR * self.detector.small_face_limit_px(image.data.shape[1])
        k = self.params.small_face_track_margin
        return [
            (v - k * size, v + k * size)
            for _u, v, size in self.tracker.predicted(stamp_s)
            if size < limit
        ]

    def update_detections(
        self, detections: Sequence[FaceDetection], stamp_s: float
    ) -> FaceObservation:
        """Track and score detections made elsewhere (e.g. by a detector in another thread)."""
        self._token += 1
        face = self.tracker.update(detections, stamp_s)
        score = face.last_neighbors if face is not None and face.detected else 0
        return FaceObservation(float(stamp_s), score, face, tuple(detections))

    def reset(self) -> None:
        """Forget every track."""
        self.tracker.reset()
        self._since_full = 0
        self._token += 1
