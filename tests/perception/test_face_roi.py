"""The Haar search around the tracked face (TinyRenderer frames, shipped defaults).

``haar_scan.scan_rows`` evaluates OpenCV's own windows on OpenCV's own pyramid pixels: over
every row it gives ``detectMultiScale2``'s raw hits exactly, over some rows exactly the
ones there; ``HaarFaceDetector.detect_region`` gives ``detect``'s clusters near the region
or refuses (``None``); and ``FaceScorer`` searching around the tracked face reports the
same score, frame for frame, as searching every frame whole.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from hwbridge.perception.face import FaceRegion, FaceScorer, HaarFaceDetector, HaarFaceParams
from hwbridge.perception.haar_scan import pyramid_levels, scan_rows
from hwbridge.sim.bodies.create import CreateBody
from hwbridge.sim.camera import SimCamera
from hwbridge.sim.robot import LAPTOP_CAMERA_HFOV_RAD
from hwbridge.types import Image, Pose2D

from .conftest import FaceRig

pytestmark = pytest.mark.render

FOV = math.radians(60)
WHOLE = HaarFaceParams(full_search_every=1)


def _grey(bgr: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
    import cv2

    return np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), dtype=np.uint8)


def _raw(det: HaarFaceDetector, grey: npt.NDArray[np.uint8]) -> set[tuple[int, ...]]:
    p = det.params
    hits, _ = det._cascade.detectMultiScale2(
        grey, scaleFactor=p.scale_factor, minNeighbors=0, minSize=p.min_size_px
    )
    return {tuple(int(v) for v in h) for h in hits}


@pytest.fixture(scope="module")
def frames(face_rig: FaceRig) -> list[npt.NDArray[np.uint8]]:
    """A frontal face at 1 m (windows past scale 2: OpenCV's step of 1), a turned one at
    2.5 m, and the Create's laptop camera 2.2 m from a user looking at it."""
    out = []
    for dist, yaw in ((1.0, 0.0), (2.5, 10.0)):
        face_rig.person.set_head_yaw(math.radians(yaw))
        face_rig.place(0.0, dist)
        out.append(face_rig.render())
    robot = CreateBody(face_rig.world, pose=Pose2D(2.2, 0.0, math.pi))
    try:
        cam = SimCamera(
            face_rig.world,
            robot.camera_mount,
            width=640,
            height=480,
            hfov_rad=LAPTOP_CAMERA_HFOV_RAD,
        )
        face_rig.place(0.0, 50.0)  # the rig's own camera out of the way
        pos, _ = cam.pose()
        face_rig.person.look_at(*pos)
        out.append(cam.render())
    finally:
        robot.remove()
        face_rig.person.set_head_yaw(0.0)
    return out


def test_scan_of_every_row_is_opencvs_search_hit_for_hit(
    frames: list[npt.NDArray[np.uint8]],
) -> None:
    det = HaarFaceDetector()
    p = det.params
    for bgr in frames:
        grey = _grey(bgr)
        levels = pyramid_levels(
            (grey.shape[1], grey.shape[0]), det.window_px, p.scale_factor, p.min_size_px, None
        )
        assert any(lv.ystep == 1 for lv in levels) and any(lv.ystep == 2 for lv in levels)
        raw, cover = scan_rows(det._cascade, grey, levels, 0, grey.shape[0])
        full = _raw(det, grey)
        assert len(full) >= 3
        assert sorted(tuple(r) for r in raw) == sorted(full)
        assert all(c.got_lo == -math.inf and c.got_hi == math.inf for c in cover)


def test_scan_of_some_rows_gives_the_full_search_hits_there(
    frames: list[npt.NDArray[np.uint8]],
) -> None:
    det = HaarFaceDetector()
    p = det.params
    dropped = 0
    for bgr in frames:
        grey = _grey(bgr)
        full = _raw(det, grey)
        face = det.detect(bgr)[0]
        top, bottom = face.y - 0.1 * face.h, face.y + 1.1 * face.h  # through the cluster
        levels = pyramid_levels(
            (grey.shape[1], grey.shape[0]), det.window_px, p.scale_factor, p.min_size_px, None
        )
        raw = {tuple(r) for r in scan_rows(det._cascade, grey, levels, top, bottom)[0]}
        inside = {r for r in full if r[1] >= top + 1 and r[1] + r[3] <= bottom - 1}
        assert raw <= full  # no window OpenCV does not evaluate
        assert inside <= raw  # and every one it evaluates in those rows
        assert inside
        dropped += len(full - raw)
    assert dropped > 0  # the rows did leave hits out


def test_region_clusters_are_the_whole_frames_or_refused(
    frames: list[npt.NDArray[np.uint8]],
) -> None:
    det = HaarFaceDetector()
    for bgr in frames:
        whole = det.detect(bgr)
        best = whole[0]
        u, v = best.center
        got = det.detect_region(bgr, FaceRegion(u + 3.0, v - 2.0, best.size * 1.1))
        assert got is not None
        assert got[0] == best  # same box, same neighbour count
        assert all(d in whole for d in got)
        # a region that cuts through the face's cluster is refused, not miscounted
        assert det.detect_region(bgr, FaceRegion(u, v + 1.4 * best.size, best.size)) is None


@pytest.mark.parametrize("dist_m", [1.0, 3.5])
def test_scorer_around_the_track_scores_as_the_whole_frame(
    face_rig: FaceRig, dist_m: float
) -> None:
    """A user turning their head and drifting across the image, frame by frame: the
    default scorer (searching around the tracked face) reports exactly the scores and face
    boxes of one searching every frame whole. At 3.5 m the face is below the cascade's
    window: the small-face pass scores it."""
    seq = []
    for yaw in (0.0, 6.0, 12.0):
        face_rig.person.set_head_yaw(math.radians(yaw))
        face_rig.place(0.0, dist_m)
        img = face_rig.render()
        for _ in range(3):  # drifting down and left, 1 and 2 px a frame
            seq.append(np.roll(img, (len(seq), -2 * len(seq)), axis=(0, 1)))
    face_rig.person.set_head_yaw(0.0)
    whole, region = FaceScorer(WHOLE), FaceScorer()
    for i, frame in enumerate(seq):
        a = whole.update(Image(i / 30.0, frame, FOV))
        b = region.update(Image(i / 30.0, frame, FOV))
        assert (a.score, a.face) == (b.score, b.face), i
    assert region.region_frames >= 5  # most frames were searched around the face
    assert whole.region_frames == 0
    assert a.score > 0
