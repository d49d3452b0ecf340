"""OpenCV's Haar cascade search restricted to some rows and window sizes, window for window.

``CascadeClassifier.detectMultiScale`` (OpenCV 4.x, ``cascadedetect.cpp``) searches an image
pyramid: for every scale ``s`` of ``1, f, f^2, ...`` (``f = scaleFactor``, computed in double
and stored as float) whose window ``round(24 s)`` is within ``minSize``..``maxSize`` it
resizes the whole image to ``(round(W / s), round(H / s))`` (``INTER_LINEAR_EXACT`` in the
OpenCV we ship against; plain ``INTER_LINEAR`` gives other pixels) and evaluates the
cascade's 24 x 24 window on rows ``0, ystep, 2 ystep, ...`` (``ystep`` 2 below scale 2, else
1), each row from ``x = 0`` in steps of ``ystep``, skipping one more step after a window that
fails the first stage. A raw hit at ``(x, y)`` of scale ``s`` is the frame rectangle
``(round(x s), round(y s), round(24 s), round(24 s))`` (float arithmetic).

:func:`scan_rows` does the same search on the rows ``[top, bottom)`` of each scale only,
by resizing the whole image per scale exactly as OpenCV does and running the cascade at its
native window on a full-width crop of those rows, whose first row is on the scale's row grid
(at scale >= 2, on the crop upscaled 2x by pixel repetition and searched at OpenCV's scale
2, which gives back the crop's very pixels and OpenCV's step of 1). Every window it
evaluates is one OpenCV evaluates, on the same pixels, after the same windows of its row: so
its raw hits are exactly the full search's raw hits whose windows lie in those rows
(checked window for window on rendered frames in ``tests/perception/test_face_roi.py``).
What it cannot see are the full search's hits outside the rows;
:class:`LevelCoverage` says which rows each scale covered, for the caller to check that a
cluster of hits could have no member outside them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

__all__ = ["LevelCoverage", "PyramidLevel", "pyramid_levels", "scan_rows"]


@dataclass(frozen=True)
class PyramidLevel:
    """One scale of OpenCV's search (image pixels of the searched image)."""

    #: the scale, exactly as OpenCV stores it (a float32 value)
    scale: float
    #: side of the scale's window in the searched image, pixels (``round(24 scale)``)
    window_px: int
    #: size of the image resized to this scale, ``(width, height)`` pixels
    size: tuple[int, int]
    #: OpenCV's row and column step at this scale
    ystep: int


@dataclass(frozen=True)
class LevelCoverage:
    """Which window tops one scale's search evaluated, as rows of the searched image.

    ``full_*``: the tops the whole-image search evaluates; ``got_*``: the tops
    :func:`scan_rows` evaluated (``got_lo > got_hi`` when none). An end of the ``got``
    interval that reaches the image's edge is infinite (nothing lies beyond it for either).
    """

    window_px: float
    full_lo: float
    full_hi: float
    got_lo: float
    got_hi: float


def _round_f32(v: float) -> int:
    """OpenCV's ``cvRound`` of a float (nearest, ties to even)."""
    return int(np.rint(np.float32(v)))


def pyramid_levels(
    image_size: tuple[int, int],
    window: tuple[int, int],
    scale_factor: float,
    min_size: tuple[int, int],
    max_size: tuple[int, int] | None,
) -> list[PyramidLevel]:
    """The scales ``detectMultiScale`` searches for an image of ``image_size`` ``(w, h)``
    (``max_size`` ``None`` or zero: no upper bound), smallest window first."""
    w, h = image_size
    ww, wh = window
    mx = max_size if max_size is not None and max_size[0] and max_size[1] else (w, h)
    every: list[np.float32] = []
    factor = 1.0
    while True:
        if round(ww * factor) > w or round(wh * factor) > h:
            break
        every.append(np.float32(factor))
        factor *= scale_factor
    out: list[PyramidLevel] = []
    for s in every:
        sw, sh = _round_f32(np.float32(ww) * s), _round_f32(np.float32(wh) * s)
        if sw > mx[0] or sh > mx[1]:
            break
        if sw < min_size[0] or sh < min_size[1]:
            continue
        size = (_round_f32(np.float32(w) / s), _round_f32(np.float32(h) / s))
        out.append(PyramidLevel(float(s), sw, size, 1 if s >= 2.0 else 2))
    return out


def scan_rows(
    cascade: Any,
    grey: npt.NDArray[np.uint8],
    levels: list[PyramidLevel],
    top_px: float,
    bottom_px: float,
    min_window_px: float = 0.0,
    max_window_px: float = math.inf,
) -> tuple[list[list[int]], list[LevelCoverage]]:
    """Raw hits (``[x, y, w, h]``, image pixels) of the whole-image search at ``levels`` whose
    windows lie in the rows ``[top_px, bottom_px)``, and what each level covered.

    Args:
        cascade: a loaded ``cv2.CascadeClassifier`` (not shared with another thread).
        grey: the searched image (the one ``detectMultiScale`` would get).
        levels: scales of :func:`pyramid_levels` for this image (any subset).
        top_px, bottom_px: rows of ``grey``.
        min_window_px, max_window_px: levels whose window is outside these sizes (pixels
            of ``grey``) are not searched (their coverage is empty).
    """
    h, w = grey.shape[:2]
    win_w, win_h = (int(v) for v in cascade.getOriginalWindowSize())
    raw: list[list[int]] = []
    cover: list[LevelCoverage] = []
    for lv in levels:
        s = np.float32(lv.scale)
        lw, lh = lv.size
        full_hi = float((lh - win_h) * s)
        y0 = max(0, math.floor(top_px / float(s)))
        y0 -= y0 % lv.ystep
        y1 = min(lh, math.ceil(bottom_px / float(s)) + 1)
        if not (min_window_px <= lv.window_px <= max_window_px) or y1 - y0 < win_h or lw < win_w:
            cover.append(LevelCoverage(lv.window_px, 0.0, full_hi, math.inf, -math.inf))
            continue
        if lv.size == (w, h):
            img = grey
        else:
            img = np.asarray(
                cv2.resize(grey, lv.size, interpolation=cv2.INTER_LINEAR_EXACT), dtype=np.uint8
            )
        crop = np.ascontiguousarray(img[y0:y1])
        if lv.ystep == 2:
            hits, _ = cascade.detectMultiScale2(
                crop,
                scaleFactor=1.1,
                minNeighbors=0,
                minSize=(win_w, win_h),
                maxSize=(win_w, win_h),
            )
            pts = [(int(x), int(y)) for x, y, _w, _h in hits]
        else:
            up = np.repeat(np.repeat(crop, 2, axis=0), 2, axis=1)
            hits, _ = cascade.detectMultiScale2(
                up,
                scaleFactor=2.0,
                minNeighbors=0,
                minSize=(2 * win_w, 2 * win_h),
                maxSize=(2 * win_w, 2 * win_h),
            )
            pts = [(int(x) // 2, int(y) // 2) for x, y, _w, _h in hits]
        sw, sh = lv.window_px, _round_f32(np.float32(win_h) * s)
        raw.extend(
            [_round_f32(np.float32(x) * s), _round_f32(np.float32(y + y0) * s), sw, sh]
            for x, y in pts
        )
        got_lo = -math.inf if y0 == 0 else float(y0 * s)
        got_hi = math.inf if y1 == lh else float((y1 - win_h) * s)
        cover.append(LevelCoverage(lv.window_px, 0.0, full_hi, got_lo, got_hi))
    return raw, cover
