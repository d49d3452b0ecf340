"""``hwbridge calibrate p1-perception``: fit the modelled paper-1 perception on the rendered one.

The modelled mode of the ``p1_demo`` scenario
(:mod:`hwbridge.perception.p1_modelled`) draws face scores and gesture decisions instead of
rendering. This command measures what it draws, with the *rendered* pipeline the
behaviour runs (:class:`~hwbridge.behaviours.select_and_command.RenderedPerception`:
Haar :class:`~hwbridge.perception.face.FaceScorer` with its Kalman tracker, and the
shipped AdaBoost.MH :class:`~hwbridge.perception.gesture.GestureRecognizer`) on a
simulated Create's 640 x 480 laptop camera (0.30 m up, 30 deg up, 60 deg wide, 30 fps; the
sim Create's ``camera_pitch_rad``) in a TinyRenderer world:

* face: a seeded person (height and clothes drawn per repetition) stands ``d`` m in front
  of the camera facing it with the head turned by ``yaw``; ``frames`` consecutive frames
  go through a fresh scorer and the last frame's score is kept (the tracker confirms a face
  on its third hit). Per grid cell: mean, standard deviation and the fraction of non-zero
  scores, over ``reps`` people with a few cm of position jitter. Only faces wholly in the
  frame count (:func:`~hwbridge.perception.p1_modelled.face_in_view`; the model tests
  that geometrically per person): a person whose face is out of view is redrawn (up to
  ``redraws`` times), and a distance where no drawn face is in view (nearer than
  1.0-1.4 m, by height, for the 30 deg-tilted Create camera) copies the nearest
  calibrated row;
* gesture: the person looks at the camera and waves one hand from 0.5 s; frames go through
  scorer and recogniser until the first decision or ``timeout_s``. Per distance: latency
  (wave start -> decision) mean and std over correct decisions, the fraction correct and
  mirrored; idle sequences give the false-command rate. Sequences of a person whose face
  is out of view are redrawn the same way.

Everything is seeded (``--seed``); the output is a JSON model (default: print where it was
written). The shipped model is ``hwbridge/perception/models/p1_perception.json``, made with
the defaults.
"""

from __future__ import annotations

import argparse
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hwbridge.perception.p1_modelled import (
    FaceGrid,
    GestureCurve,
    P1PerceptionModel,
    face_in_view,
)

__all__ = ["CalibrationParams", "calibrate", "register_calibration"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CalibrationParams:
    """What ``calibrate`` measures (defaults: the shipped model's)."""

    #: 1.0-1.5 m: where the face leaves the top of the Create's tilted camera; 3-4.5 m:
    #: faces under the cascade's window, scored by the small-face pass (p1_demo's side
    #: robots are up to ~4.4 m from a user 4 m from the row)
    face_distances_m: tuple[float, ...] = (1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5)
    #: 5 and 10 deg: p1_demo's gaze noise (std up to 8 deg) falls between 0 and 15
    face_yaws_deg: tuple[float, ...] = (0.0, 5.0, 10.0, 15.0, 30.0, 45.0, 60.0, 90.0)
    face_reps: int = 4
    face_frames: int = 4
    redraws: int = 8
    #: 1.0-1.25 m: where paper 1 lost close users' waves; in the sim the hand stays in the
    #: frame wherever the whole face is (docs/perception_p1.md sections 5 and 7), so these
    #: rows measure the classifier close in
    gesture_distances_m: tuple[float, ...] = (1.0, 1.25, 1.5, 2.0, 3.0, 3.5, 4.0)
    gesture_reps: int = 2
    idle_s: float = 4.0
    timeout_s: float = 4.0
    seed: int = 0


class _Rig:
    """A world with one sim Create (camera on) at the origin facing +x."""

    def __init__(self, seed: int) -> None:
        from hwbridge.sim.bodies.create import CREATE_SPECS
        from hwbridge.sim.robot import open_sim_create
        from hwbridge.sim.world import SimWorld

        self.world = SimWorld(seed=seed, renderer="tiny")
        self.robot = open_sim_create(
            self.world, name="cal", ir=False, leds=False, speaker=False, odom_noise=False
        )
        self.world.run_for(0.25)
        cam: Any = self.robot.camera
        self.cam = cam
        #: The camera mount's pitch, rad (negative: up), as the sim Create has it.
        self.robot_pitch_rad = float(CREATE_SPECS["create2"].camera_pitch_rad)
        self.frame_steps = round(1.0 / (30.0 * self.world.dt))

    def person(self, rng: np.random.Generator, d: float, redraws: int = 0) -> Any:
        """A person ``d`` m in front of the camera, facing it; with ``redraws`` > 0 one
        whose face is in view (up to ``redraws`` new draws), else ``None``."""
        from hwbridge.sim.person import Person, random_appearance

        cx, cy, _ = self.cam.pose()[0]
        for _ in range(max(1, redraws)):
            jx, jy = rng.uniform(-0.03, 0.03, size=2)
            person = Person(
                self.world, cx + d + jx, cy + jy, math.pi, appearance=random_appearance(rng)
            )
            if redraws <= 0 or self.in_view(person, d):
                return person
            person.remove()
        return None

    def in_view(self, person: Any, d: float) -> bool:
        """The person's face box is wholly inside the frame (vertically)."""
        uv = self.cam.project(person.face_center_world())
        if uv is None:
            return False
        k = self.cam.intrinsics
        return face_in_view(math.atan((k.cy_px - uv[1]) / k.fy_px), d, self.cam.vfov_rad)

    def frame(self) -> Any:
        self.world.step(self.frame_steps)
        return self.robot.camera.latest()

    def close(self) -> None:
        self.robot.close()
        self.world.close()


def _fill_rows(a: np.ndarray, have: Sequence[bool]) -> None:
    """Rows without data copy the nearest row with data (in place)."""
    idx = [i for i, ok in enumerate(have) if ok]
    if not idx:
        return
    for i, ok in enumerate(have):
        if not ok:
            a[i] = a[min(idx, key=lambda j: abs(j - i))]


def calibrate_face(p: CalibrationParams, rig: _Rig, rng: np.random.Generator) -> FaceGrid:
    """The face score grid (see the module docstring)."""
    from hwbridge.perception.face import FaceScorer

    nd, ny = len(p.face_distances_m), len(p.face_yaws_deg)
    mean, std, pdet = np.zeros((nd, ny)), np.zeros((nd, ny)), np.zeros((nd, ny))
    counts = np.zeros(nd)
    for i, d in enumerate(p.face_distances_m):
        for r in range(p.face_reps):
            person = rig.person(rng, d, p.redraws)
            if person is None:
                continue
            counts[i] += 1
            fx, fy, fz = person.face_center_world()
            cx, cy, cz = rig.cam.pose()[0]
            pitch = math.atan2(fz - cz, math.hypot(fx - cx, fy - cy))  # looks down at it
            for j, yaw in enumerate(p.face_yaws_deg):
                sign = 1.0 if (r % 2 == 0) else -1.0
                person.set_head(sign * math.radians(yaw), pitch)
                scorer = FaceScorer()
                score = 0
                for _ in range(p.face_frames):
                    img = rig.frame()
                    score = scorer.update(img).score
                mean[i, j] += score
                std[i, j] += score * score
                pdet[i, j] += score > 0
            person.remove()
        _log.info("face: %.2f m done (%d people in view)", d, counts[i])
    n = np.maximum(counts, 1.0)[:, None]
    mean /= n
    std = np.sqrt(np.maximum(0.0, std / n - mean**2))
    pdet /= n
    have = [bool(c > 0) for c in counts]
    for a in (mean, std, pdet):
        _fill_rows(a, have)

    def t2(a: np.ndarray) -> tuple[tuple[float, ...], ...]:
        return tuple(tuple(float(x) for x in row) for row in a)

    return FaceGrid(
        tuple(p.face_distances_m),
        tuple(math.radians(y) for y in p.face_yaws_deg),
        t2(mean),
        t2(std),
        t2(pdet),
    )


def _sequence(
    rig: _Rig,
    rng: np.random.Generator,
    d: float,
    side: str | None,
    duration_s: float,
    redraws: int,
) -> list[tuple[float, str]] | None:
    """Decisions ``(t from wave start, label)`` of a rendered pipeline over one sequence
    (``None``: no drawn person's face was in view)."""
    from hwbridge.behaviours.select_and_command import RenderedPerception

    person = rig.person(rng, d, redraws)
    if person is None:
        return None
    cam_pos = rig.cam.pose()[0]
    person.look_at(*cam_pos)
    perc = RenderedPerception()
    t0 = rig.world.now() + 0.5
    if side is not None:
        person.wave(
            "left" if side == "left" else "right",
            t0,
            frequency_hz=float(rng.uniform(1.0, 2.0)),
            amplitude_rad=math.radians(float(rng.uniform(20.0, 40.0))),
        )
    out: list[tuple[float, str]] = []
    while rig.world.now() < t0 + duration_s:
        rig.frame()
        now = rig.world.now()
        perc.face_score(rig.robot, now)
        g = perc.gesture(rig.robot, now)
        if g is not None:
            out.append((now - t0, g))
            if side is not None:
                break
            perc.reset_gesture()
    person.remove()
    return out


def calibrate_gesture(p: CalibrationParams, rig: _Rig, rng: np.random.Generator) -> GestureCurve:
    """The gesture decision curve (see the module docstring)."""
    from hwbridge.perception.gesture import GestureClassifier

    window_s = GestureClassifier.load().window_frames / 30.0
    rows: list[tuple[float, float, float, float, float] | None] = []
    for d in p.gesture_distances_m:
        lats: list[float] = []
        correct = mirror = total = 0
        for _ in range(p.gesture_reps):
            for side in ("left", "right"):
                dec = _sequence(rig, rng, d, side, p.timeout_s, p.redraws)
                if dec is None:
                    continue
                total += 1
                if dec:
                    t, label = dec[0]
                    if label == f"wave_{side}":
                        correct += 1
                        lats.append(t)
                    else:
                        mirror += 1
        false = _sequence(rig, rng, d, None, p.idle_s, p.redraws)
        if total == 0 or false is None:
            rows.append(None)
            _log.info("gesture: %.1f m: no face in view", d)
            continue
        rows.append(
            (
                float(np.mean(lats)) if lats else p.timeout_s,
                float(np.std(lats)) if len(lats) > 1 else 0.1,
                correct / total,
                mirror / total,
                len(false) / p.idle_s,
            )
        )
        _log.info("gesture: %.1f m: %d/%d correct, %d mirrored", d, correct, total, mirror)
    have = [r is not None for r in rows]
    arr = np.array([r if r is not None else (0.0,) * 5 for r in rows], dtype=np.float64)
    _fill_rows(arr, have)
    cols = [tuple(float(x) for x in arr[:, k]) for k in range(5)]
    return GestureCurve(
        tuple(p.gesture_distances_m), cols[0], cols[1], cols[2], cols[3], cols[4], window_s
    )


def calibrate(p: CalibrationParams | None = None) -> P1PerceptionModel:
    """Measure the rendered pipeline and return the fitted model."""
    p = p or CalibrationParams()
    rng = np.random.default_rng(p.seed)
    rig = _Rig(p.seed)
    t0 = time.perf_counter()
    try:
        face = calibrate_face(p, rig, rng)
        gesture = calibrate_gesture(p, rig, rng)
        hfov = float(rig.cam.hfov_rad)
        vfov = float(rig.cam.vfov_rad)
    finally:
        rig.close()
    from hwbridge.perception.face import HaarFaceParams

    def plain(v: Any) -> Any:
        return list(v) if isinstance(v, tuple) else v

    prov = {
        "command": "hwbridge calibrate p1-perception",
        "params": {k: plain(v) for k, v in vars(p).items()},
        "face_params": {k: plain(v) for k, v in vars(HaarFaceParams()).items()},
        "camera": (
            f"sim Create laptop camera {rig.cam.width}x{rig.cam.height}, "
            f"{math.degrees(hfov):.0f} deg, "
            f"{-math.degrees(rig.robot_pitch_rad):.0f} deg up, TinyRenderer"
        ),
        "wall_time_s": round(time.perf_counter() - t0, 1),
    }
    return P1PerceptionModel(face, gesture, hfov, provenance=prov, vfov_rad=vfov)


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(x) for x in text.split(",") if x.strip())


def register_calibration(sub: Any) -> None:
    """Add ``p1-perception`` under ``hwbridge calibrate`` (whose subparsers are ``sub``;
    the ``calibrate`` command itself is made by :mod:`hwbridge.perception.calibrate_cli`)."""
    p = sub.add_parser(
        "p1-perception",
        help="paper 1's face score and gesture decision models (for p1_demo's modelled mode)",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    d = CalibrationParams()
    p.add_argument("--out", type=Path, default=Path("p1_perception.json"), help="output file")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--face-distances", type=_floats, default=d.face_distances_m, metavar="M,..")
    p.add_argument("--face-yaws", type=_floats, default=d.face_yaws_deg, metavar="DEG,..")
    p.add_argument("--face-reps", type=int, default=d.face_reps)
    p.add_argument("--gesture-distances", type=_floats, default=d.gesture_distances_m)
    p.add_argument("--gesture-reps", type=int, default=d.gesture_reps)
    p.add_argument(
        "--redraws", type=int, default=d.redraws, help="draws per person for a face in view"
    )
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    params = CalibrationParams(
        face_distances_m=tuple(args.face_distances),
        face_yaws_deg=tuple(args.face_yaws),
        face_reps=args.face_reps,
        gesture_distances_m=tuple(args.gesture_distances),
        gesture_reps=args.gesture_reps,
        redraws=args.redraws,
        seed=args.seed,
    )
    model = calibrate(params)
    model.save(args.out)
    _log.warning("wrote %s", args.out)
    return 0


def main(argv: Sequence[str] | None = None) -> int:  # pragma: no cover - convenience
    parser = argparse.ArgumentParser(prog="hwbridge-calibrate")
    register_calibration(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return int(args.func(args))
