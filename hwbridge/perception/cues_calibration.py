"""Measure paper 2's detectors in rendered mode and fit the modelled mode's cue model.

Each ``measure_*`` function builds seeded sim scenes, runs the *real* detector on the sim's
sensor output and scores it against ground truth:

* :func:`measure_hog`: OpenCV HOG (:class:`TorsoDetector` with the sim Husky's settings,
  :data:`~hwbridge.perception.cues_rendered.SIM_HUSKY_TORSO`, unless told) on the sim
  Husky's rendered Kinect frames, one person per scene (appearance from the scene's seed, a
  random bearing inside the field of view), against range (camera to the person's axis) and
  body yaw (0 = facing the camera). A detection is a *true positive* when its box overlaps
  the person's ground-truth HOG box (the projected head-to-feet span is 96/128 of the box
  height, width half the height) with IoU >= 0.5 (the PASCAL criterion); a box whose centre
  column falls on the person but that fails the IoU test is *partial* (e.g. only the legs
  when the body is cut by the image; their size relative to the ground-truth box is kept),
  anything else a *false positive*. True positives give the (box height, range) pairs of the
  linear range fit;
* :func:`measure_legs`: IAV + the seed's leg patterns (:class:`LegDetector`) on the sim
  Husky's SICK scans of a person at a random bearing within the laser's 270 deg; a leg is
  detected when a detection lies within 0.2 m of its axis; errors are range and bearing
  from the laser; false positives are detections farther than 0.5 m from every leg, in a
  room with box obstacles;
* :func:`measure_sound`: the sim Kinect array + MUSIC (:class:`SimMicrophoneArray`) hearing
  one talker at a given SNR; a window is a detection when the strongest reported source is
  within 30 deg of the talker; false positives are windows with a source and no talker.
  Then the same talker *behind* the array (100-260 deg, at ``behind_snr_db``, a world of its
  own so the front tables do not change): how often the report is her true azimuth and how
  often her front mirror image (within 30 deg of either), the ``p_report_back`` the
  modelled mode draws with.

:func:`fit_cue_model` turns the measurements into the JSON model that
:class:`~hwbridge.perception.cues_modelled.ModelledCues` draws from
(``hwbridge calibrate p2-cues`` writes ``hwbridge/perception/models/p2_cues.json``).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from hwbridge.errors import InvalidCommand
from hwbridge.perception.legs import LegDetector, LegParams
from hwbridge.perception.torso import LinearRangeFit, TorsoDetector, TorsoParams
from hwbridge.types import Pose2D, wrap_angle

__all__ = [
    "DEFAULT_RANGES_M",
    "DEFAULT_YAWS_DEG",
    "fit_cue_model",
    "fit_sound_model",
    "gt_hog_box",
    "iou",
    "measure_hog",
    "measure_hog_variants",
    "measure_legs",
    "measure_sound",
]

_log = logging.getLogger(__name__)

#: Ranges (camera to person, m) and body yaws (deg) of the HOG table.
DEFAULT_RANGES_M: tuple[float, ...] = (1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0, 7.0, 8.0)
DEFAULT_YAWS_DEG: tuple[float, ...] = (0.0, 30.0, 45.0, 60.0, 90.0)
#: Ranges of the leg table (laser to person, m).
LEG_RANGES_M: tuple[float, ...] = (0.75, 1.5, 3.0, 5.0, 7.0, 9.0, 11.0)
#: SNRs of the sound table (talker level at the array over the ambient noise, dB).
SOUND_SNRS_DB: tuple[float, ...] = (-10.0, -5.0, 0.0, 5.0, 10.0, 15.0, 20.0, 30.0)
#: The HOG window holds a 96 px person in 128 px (Dalal and Triggs).
HOG_BOX_TO_BODY = 128.0 / 96.0
#: The sim Husky's laser mount in the robot frame (``hwbridge.sim.bodies.husky``).
SIM_HUSKY_LASER_MOUNT = Pose2D(0.4127, 0.0, 0.0)

Box = tuple[float, float, float, float]


def iou(a: Box, b: Box) -> float:
    """Intersection over union of two ``(x, y, w, h)`` boxes."""
    ix = max(0.0, min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = a[2] * a[3] + b[2] * b[3] - inter
    return inter / union if union > 0.0 else 0.0


def gt_hog_box(u_px: float, v_top_px: float, v_feet_px: float) -> Box:
    """The HOG box a person spanning rows ``v_top``..``v_feet`` at column ``u`` should get."""
    body = v_feet_px - v_top_px
    h = HOG_BOX_TO_BODY * body
    w = 0.5 * h
    return (u_px - 0.5 * w, 0.5 * (v_top_px + v_feet_px) - 0.5 * h, w, h)


def measure_hog(
    *,
    scenes: int = 8,
    ranges_m: Sequence[float] = DEFAULT_RANGES_M,
    yaws_deg: Sequence[float] = DEFAULT_YAWS_DEG,
    seed: int = 0,
    renderer: str = "auto",
    params: TorsoParams | None = None,
) -> dict[str, Any]:
    """HOG detection rate against range and yaw over ``scenes`` seeded scenes.

    ``params``: the detector's settings; default the sim Husky's
    (:data:`~hwbridge.perception.cues_rendered.SIM_HUSKY_TORSO`).

    Returns a JSON-able dict: ``tp``/``partial``/``frames`` tables (ranges x yaws), the false
    positives, the (box height, range) pairs and the box centre and height errors of the
    true positives, ``person_boxes`` (every box on the person: range, yaw, box height, 1 for
    a true positive, 0 for a partial) and the detector's wall time per frame.
    """
    return measure_hog_variants(
        {"": params},
        scenes=scenes,
        ranges_m=ranges_m,
        yaws_deg=yaws_deg,
        seed=seed,
        renderer=renderer,
    )[""]


def measure_hog_variants(
    variants: Mapping[str, TorsoParams | None],
    *,
    scenes: int = 8,
    ranges_m: Sequence[float] = DEFAULT_RANGES_M,
    yaws_deg: Sequence[float] = DEFAULT_YAWS_DEG,
    seed: int = 0,
    renderer: str = "auto",
) -> dict[str, dict[str, Any]]:
    """:func:`measure_hog` for several detector settings on the same rendered frames (so
    that their rates and costs compare side by side); one result per variant name."""
    import hwbridge
    from hwbridge.perception.cues_rendered import SIM_HUSKY_TORSO
    from hwbridge.sim.person import Person
    from hwbridge.sim.world import SimWorld

    if not variants:
        raise InvalidCommand("measure_hog_variants needs at least one variant")
    nr, ny = len(ranges_m), len(yaws_deg)
    acc = {
        name: _HogTally(TorsoDetector(p or SIM_HUSKY_TORSO), nr, ny) for name, p in variants.items()
    }
    renderer_name = ""
    for s in range(scenes):
        with SimWorld(seed=seed + s, renderer=renderer) as world:  # type: ignore[arg-type]
            renderer_name = world.renderer_name
            robot = hwbridge.open_robot(
                "husky", backend="sim", world=world, laser=False, microphones=False, speaker=False
            )
            cam: Any = robot.camera
            rng = world.spawn_rng()
            person = Person(world, 3.0, 0.0, math.pi, name=f"scene{s}")
            height = person.appearance.height_m
            world.step()
            (cx, cy, _), _ = cam.pose()
            half_fov = 0.5 * cam.hfov_rad
            for i, r in enumerate(ranges_m):
                for j, yaw in enumerate(yaws_deg):
                    # a bearing that keeps the body (±0.3 m) inside the image
                    lim = max(0.0, half_fov - math.atan2(0.3, r) - math.radians(2.0))
                    brg = float(rng.uniform(-lim, lim))
                    px, py = cx + r * math.cos(brg), cy + r * math.sin(brg)
                    sign = 1.0 if rng.random() < 0.5 else -1.0
                    facing = math.atan2(cy - py, cx - px) + sign * math.radians(yaw)
                    person.set_pose(px, py, facing)
                    img = _as_image(cam.render(), cam.hfov_rad)
                    top = cam.project((px, py, height))
                    feet = cam.project((px, py, 0.0))
                    gt = gt_hog_box(top[0], top[1], feet[1])
                    for tally in acc.values():
                        tally.score(img, gt, top[0], i, j, float(r), float(yaw))
            robot.close()
    return {
        name: {
            "renderer": renderer_name,
            "scenes": scenes,
            "seed": seed,
            "ranges_m": [float(r) for r in ranges_m],
            "yaws_deg": [float(y) for y in yaws_deg],
            **t.result(),
        }
        for name, t in acc.items()
    }


class _HogTally:
    """One detector's counts over the frames of :func:`measure_hog_variants`."""

    def __init__(self, detector: TorsoDetector, nr: int, ny: int) -> None:
        self.detector = detector
        self.tp = np.zeros((nr, ny), dtype=np.int64)
        self.partial = np.zeros((nr, ny), dtype=np.int64)
        self.frames = np.zeros((nr, ny), dtype=np.int64)
        self.fp = 0
        self.pairs: list[tuple[float, float]] = []
        self.du: list[float] = []
        self.ratio: list[float] = []
        self.partial_boxes: list[tuple[float, float, float]] = []  # (range, h / gt h, du / gt h)
        self.person_boxes: list[tuple[float, float, float, int]] = []
        self.wall_s = 0.0

    def score(self, img: Any, gt: Box, u_px: float, i: int, j: int, r: float, yaw: float) -> None:
        t0 = time.perf_counter()
        boxes = self.detector.boxes(img)
        self.wall_s += time.perf_counter() - t0
        self.frames[i, j] += 1
        got_tp = False
        part: list[tuple[float, float, float]] = []
        for box, _score in boxes:
            b = (box.x_px, box.y_px, box.width_px, box.height_px)
            if iou(b, gt) >= 0.5:
                if not got_tp:
                    self.pairs.append((box.height_px, r))
                    self.du.append(box.centre_u_px - u_px)
                    self.ratio.append(box.height_px / gt[3])
                    self.person_boxes.append((r, yaw, box.height_px, 1))
                got_tp = True
            elif abs(box.centre_u_px - u_px) < 0.5 * gt[2]:
                part.append((r, box.height_px / gt[3], (box.centre_u_px - u_px) / gt[3]))
                self.person_boxes.append((r, yaw, box.height_px, 0))
            else:
                self.fp += 1
        self.tp[i, j] += got_tp
        if part and not got_tp:
            self.partial[i, j] += 1
            self.partial_boxes.append(part[0])

    def result(self) -> dict[str, Any]:
        n = int(self.frames.sum())
        p = self.detector.params
        return {
            "detector": {
                "win_stride_px": list(p.win_stride_px),
                "padding_px": list(p.padding_px),
                "scale": p.scale,
                "group_threshold": p.group_threshold,
                "border_px": list(p.border_px),
                "border_mode": p.border_mode,
                "image_scale": p.image_scale,
            },
            "tp": self.tp.tolist(),
            "partial": self.partial.tolist(),
            "frames": self.frames.tolist(),
            "false_positives": self.fp,
            "pairs": self.pairs,
            "centre_error_px": self.du,
            "height_ratio": self.ratio,
            "partial_boxes": self.partial_boxes,
            "person_boxes": self.person_boxes,
            "detector_ms_per_frame": 1e3 * self.wall_s / max(n, 1),
        }


def _as_image(data: Any, hfov_rad: float) -> Any:
    from hwbridge.types import Image

    return Image(stamp_s=0.0, data=data, horizontal_fov_rad=hfov_rad, frame_id="camera")


def measure_legs(
    *,
    scenes: int = 6,
    ranges_m: Sequence[float] = LEG_RANGES_M,
    scans_per_range: int = 3,
    seed: int = 0,
) -> dict[str, Any]:
    """Leg detection rate, range and bearing errors against range, and false positives."""
    import hwbridge
    from hwbridge.sim.person import Person
    from hwbridge.sim.scene import add_box_obstacle, build_room
    from hwbridge.sim.world import SimWorld

    det = LegDetector(LegParams(sensor_mount=SIM_HUSKY_LASER_MOUNT))
    nr = len(ranges_m)
    hits = np.zeros(nr, dtype=np.int64)
    legs_seen = np.zeros(nr, dtype=np.int64)
    err_r: list[list[float]] = [[] for _ in range(nr)]
    err_b: list[list[float]] = [[] for _ in range(nr)]
    fp = 0
    fp_scans = 0
    for s in range(scenes):
        with SimWorld(seed=seed + s, renderer="tiny") as world:
            robot = hwbridge.open_robot(
                "husky", backend="sim", world=world, camera=False, microphones=False, speaker=False
            )
            rng = world.spawn_rng()
            person = Person(world, 3.0, 0.0, 0.0)
            world.step()
            lx, ly = SIM_HUSKY_LASER_MOUNT.x_m, SIM_HUSKY_LASER_MOUNT.y_m
            for i, r in enumerate(ranges_m):
                for _ in range(scans_per_range):
                    brg = float(rng.uniform(-math.radians(130), math.radians(130)))
                    person.set_pose(
                        lx + r * math.cos(brg), ly + r * math.sin(brg), float(rng.uniform(-3, 3))
                    )
                    world.run_for(0.04)
                    scan = robot.ranges.latest()
                    assert scan is not None
                    dets = det.detect(scan)
                    left, right = person.leg_points_world(0.45)
                    for leg in (left, right):
                        legs_seen[i] += 1
                        d = [math.hypot(dd.x_m - leg[0], dd.y_m - leg[1]) for dd in dets]
                        if d and min(d) < 0.2:
                            k = int(np.argmin(d))
                            hits[i] += 1
                            tr = math.hypot(leg[0], leg[1])
                            err_r[i].append(dets[k].range_m - tr)
                            err_b[i].append(
                                wrap_angle(dets[k].bearing_rad - math.atan2(leg[1], leg[0]))
                            )
            robot.close()
        # clutter: a room with boxes and two people, for false positives
        with SimWorld(seed=seed + 1000 + s, renderer="tiny") as world:
            robot = hwbridge.open_robot(
                "husky", backend="sim", world=world, camera=False, microphones=False, speaker=False
            )
            rng = world.spawn_rng()
            build_room(world, 12.0, 10.0, center_xy=(2.0, 0.0))
            for _ in range(6):
                add_box_obstacle(
                    world,
                    (float(rng.uniform(1.5, 7.5)), float(rng.uniform(-4.5, 4.5))),
                    (float(rng.uniform(0.2, 0.8)), float(rng.uniform(0.2, 0.8)), 0.8),
                    yaw_rad=float(rng.uniform(-3, 3)),
                )
            people = [
                Person(world, float(rng.uniform(2, 7)), float(rng.uniform(-4, 4)), 0.0)
                for _ in range(2)
            ]
            for _ in range(scans_per_range * len(ranges_m)):
                world.run_for(0.1)
                scan = robot.ranges.latest()
                assert scan is not None
                pts = [pt for p in people for pt in p.leg_points_world(0.45)]
                for dd in det.detect(scan):
                    if min(math.hypot(dd.x_m - q[0], dd.y_m - q[1]) for q in pts) > 0.5:
                        fp += 1
                fp_scans += 1
            robot.close()
    return {
        "scenes": scenes,
        "seed": seed,
        "ranges_m": [float(r) for r in ranges_m],
        "legs": legs_seen.tolist(),
        "hits": hits.tolist(),
        "range_error_m": err_r,
        "bearing_error_rad": err_b,
        "false_positives": fp,
        "clutter_scans": fp_scans,
    }


def measure_sound(
    *,
    snrs_db: Sequence[float] = SOUND_SNRS_DB,
    windows: int = 24,
    seed: int = 0,
    behind_snr_db: float = 20.0,
) -> dict[str, Any]:
    """Sound detection rate, bearing error and MUSIC power against SNR; noise-only peaks;
    where a talker behind the linear array is reported (true azimuth or front mirror)."""
    from hwbridge.sim.microphones import SimMicrophoneArray
    from hwbridge.sim.person import Person
    from hwbridge.sim.world import Mount, SimWorld

    out_rate: list[int] = []
    out_err: list[list[float]] = []
    out_pow: list[list[float]] = []
    n_win: list[int] = []
    fp = 0
    fp_windows = 0
    for k, snr in enumerate([*snrs_db, None]):
        with SimWorld(seed=seed + k, renderer="tiny") as world:
            c = world.client
            base = int(c.createMultiBody(0.0, -1, -1, [0.0, 0.0, 1.0]))
            mic = SimMicrophoneArray(world, Mount(base), snr_db=snr)
            rng = world.spawn_rng()
            person = Person(world, 3.0, 0.0, math.pi)
            if snr is not None:
                person.add_voice(60.0)
            hits = 0
            errs: list[float] = []
            pows: list[float] = []
            last = -1
            seen = 0
            while seen < windows:
                brg = float(rng.uniform(-math.radians(80), math.radians(80)))
                src, last = _next_window(world, mic, person, brg, last)
                seen += 1
                if snr is None:
                    fp += bool(src.sources)
                    fp_windows += 1
                    continue
                if src.sources:
                    best = max(src.sources, key=lambda q: q.power)
                    e = wrap_angle(best.azimuth_rad - brg)
                    pows.append(best.power)
                    if abs(e) < math.radians(30):
                        hits += 1
                        errs.append(e)
            if snr is not None:
                out_rate.append(hits)
                out_err.append(errs)
                out_pow.append(pows)
                n_win.append(windows)
    behind = _measure_behind(windows, seed + len(snrs_db) + 1, behind_snr_db)
    return {
        "seed": seed,
        "behind": behind,
        "snr_db": [float(s) for s in snrs_db],
        "windows": n_win,
        "hits": out_rate,
        "bearing_error_rad": out_err,
        "power_db": out_pow,
        "false_positives": fp,
        "noise_windows": fp_windows,
        "min_power_db": 11.0,
    }


def _next_window(
    world: Any, mic: Any, person: Any, bearing_rad: float, last: int
) -> tuple[Any, int]:
    """Put the talker 3 m from the array at ``bearing_rad``, facing it, and step the world
    until the array has finished a localisation window after window ``last``: that window's
    result (it ended at this step, with the talker where she is) and its count."""
    person.set_pose(3.0 * math.cos(bearing_rad), 3.0 * math.sin(bearing_rad), bearing_rad + math.pi)
    while mic.localization_count == last or mic.latest() is None:
        world.step()
    src = mic.latest()
    assert src is not None
    return src, int(mic.localization_count)


def _measure_behind(windows: int, seed: int, snr_db: float) -> dict[str, Any]:
    """A talker 3 m behind the array (azimuth 100-260 deg): windows reported nearer her true
    azimuth or nearer her mirror image about the array's axis (y: ``pi - az``), within
    30 deg of it; the others (elsewhere, or nothing) are neither."""
    from hwbridge.sim.microphones import SimMicrophoneArray
    from hwbridge.sim.person import Person
    from hwbridge.sim.world import Mount, SimWorld

    at_true = at_mirror = heard = 0
    with SimWorld(seed=seed, renderer="tiny") as world:
        base = int(world.client.createMultiBody(0.0, -1, -1, [0.0, 0.0, 1.0]))
        mic = SimMicrophoneArray(world, Mount(base), snr_db=snr_db)
        rng = world.spawn_rng()
        person = Person(world, -3.0, 0.0, 0.0)
        person.add_voice(60.0)
        last = -1
        for _ in range(windows):
            brg = wrap_angle(math.pi + float(rng.uniform(-math.radians(80), math.radians(80))))
            src, last = _next_window(world, mic, person, brg, last)
            if not src.sources:
                continue
            heard += 1
            az = max(src.sources, key=lambda q: q.power).azimuth_rad
            e_true = abs(wrap_angle(az - brg))
            e_mirror = abs(wrap_angle(az - (math.pi - brg)))
            if min(e_true, e_mirror) < math.radians(30):  # the nearer of the two
                at_true += e_true < e_mirror
                at_mirror += e_mirror <= e_true
    return {
        "snr_db": snr_db,
        "windows": windows,
        "heard": heard,
        "at_true": at_true,
        "at_mirror": at_mirror,
        "seed": seed,
    }


def _std(xs: Sequence[float], floor: float) -> float:
    return max(floor, float(np.sqrt(np.mean(np.square(xs))))) if len(xs) >= 2 else floor


def fit_cue_model(
    hog: dict[str, Any], legs: dict[str, Any], sound: dict[str, Any]
) -> dict[str, Any]:
    """The modelled mode's cue model (JSON-able) from the three measurements."""
    frames = np.maximum(np.asarray(hog["frames"], dtype=np.float64), 1.0)
    p_torso = np.asarray(hog["tp"], dtype=np.float64) / frames
    p_partial = np.asarray(hog["partial"], dtype=np.float64) / frames
    pb = np.asarray(hog.get("partial_boxes", []), dtype=np.float64).reshape(-1, 3)
    ranges = np.asarray(hog["ranges_m"], dtype=np.float64)
    pairs = [(h, r) for h, r in hog["pairs"] if 3.0 <= r <= 7.0]
    fit = LinearRangeFit.from_pairs(pairs) if len(pairs) >= 2 else None
    n_frames = float(np.sum(hog["frames"]))
    ratio = np.asarray(hog["height_ratio"], dtype=np.float64)
    leg_rate = np.asarray(legs["hits"], dtype=np.float64) / np.maximum(legs["legs"], 1)
    return {
        "version": 1,
        "torso": {
            "ranges_m": ranges.tolist(),
            "yaws_deg": hog["yaws_deg"],
            "p_detect": np.round(p_torso, 4).tolist(),
            "frames": hog["frames"],
            "p_partial": np.round(p_partial, 4).tolist(),
            "partial_height_ratio": float(np.median(pb[:, 1])) if len(pb) else 0.5,
            "partial_height_log_std": float(np.std(np.log(pb[:, 1]))) if len(pb) > 1 else 0.1,
            "false_positives_per_frame": hog["false_positives"] / max(n_frames, 1.0),
            "box_height_ratio_mean": float(np.mean(ratio)) if len(ratio) else 1.0,
            "box_height_log_std": float(np.std(np.log(ratio))) if len(ratio) > 1 else 0.05,
            "centre_std_px": _std(hog["centre_error_px"], 1.0),
            "range_fit": None
            if fit is None
            else {"intercept_m": fit.intercept_m, "slope_m_per_px": fit.slope_m_per_px},
            "range_fit_pairs": len(pairs),
            "renderer": hog["renderer"],
            "detector": hog.get("detector"),
            "scenes": hog["scenes"],
            "seed": hog["seed"],
        },
        "legs": {
            "ranges_m": legs["ranges_m"],
            "p_detect_leg": np.round(leg_rate, 4).tolist(),
            "range_std_m": [_std(e, 0.005) for e in legs["range_error_m"]],
            "bearing_std_rad": [_std(e, 0.002) for e in legs["bearing_error_rad"]],
            "false_positives_per_scan": legs["false_positives"] / max(legs["clutter_scans"], 1),
            "scenes": legs["scenes"],
            "seed": legs["seed"],
        },
        "sound": fit_sound_model(sound),
    }


def fit_sound_model(sound: dict[str, Any]) -> dict[str, Any]:
    """The model's ``sound`` part from :func:`measure_sound`'s measurements (re-fit alone
    by ``hwbridge calibrate p2-cues --only sound``)."""
    snd_rate = np.asarray(sound["hits"], dtype=np.float64) / np.maximum(sound["windows"], 1)
    return {
        "snr_db": sound["snr_db"],
        "p_detect": np.round(snd_rate, 4).tolist(),
        "bearing_std_rad": [_std(e, math.radians(1.0)) for e in sound["bearing_error_rad"]],
        "power_db": [float(np.median(p)) if p else 11.0 for p in sound["power_db"]],
        "false_positives_per_window": sound["false_positives"] / max(sound["noise_windows"], 1),
        "ambient_noise_db_spl": 40.0,
        "seed": sound["seed"],
        "behind": {
            **sound["behind"],
            "p_report_back": sound["behind"]["at_true"]
            / max(sound["behind"]["at_true"] + sound["behind"]["at_mirror"], 1),
        },
    }
