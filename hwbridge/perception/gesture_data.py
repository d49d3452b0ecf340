"""Gesture training data from the emulator: seeded simulated users waving and idling,
seen by a simulated Create's laptop camera, turned into paper 1's motion features.

Each :class:`SimUser` is drawn from a seeded generator (:func:`draw_user`): distance from the
robot 1-4 m (paper 1's working range), bearing off the camera axis +-10 deg, height
1.55-1.95 m and clothes (:func:`hwbridge.sim.person.random_appearance`), wave frequency
1.0-2.0 Hz and amplitude 20-40 deg (arm speed), and the light's direction (up to 35 deg off
vertical, any azimuth). For each user three sequences are rendered through a
:class:`~hwbridge.sim.camera.SimCamera` on a Create's camera mount (0.30 m up, 30 deg up,
60 deg wide, 30 fps): waving the left hand, waving the right hand, and idling (looking at
the robot with small head movements); in every sequence the user's body sways sideways
a little (weight shifting). The user looks at the robot throughout (it is the
selected one). Features are computed with :class:`~hwbridge.perception.gesture.MotionFeatures`
at chosen times after the wave starts, for one or more window lengths ``k``.

Close in, the camera (tilted 30 deg up) loses the face above the frame: a user closer
than ~1.0-1.4 m (by height) has no face in view, so no rectangle and no decision at run
time. A feature vector is therefore only taken while the ground-truth face box lies wholly
inside the image (a Haar cascade needs the whole face); query times when it does not are
dropped and counted (:attr:`GestureDataset.out_of_view`), and a user whose face is out of
view from the start is not rendered at all (:attr:`GestureDataset.users_without_samples`).
Where the face is in view the waving arm stays in the 30 deg frame (the forearm's top comes
near the upper edge only for short users at ~1 m); the part of the user rectangle above
the image is zero, as at run time. Until 2026-12 the range was 2-4 m, chosen at the
earlier 20 deg tilt; the model then missed every wave at 1.25 m.

Choices made for cost (2 shared cores), each stated in the training report:

* frames are rendered at the feature pipeline's own flow width (160 x 120 by default)
  rather than at 640 x 480 and then downscaled;
* the user-centric rectangle is placed from the **ground-truth** face box
  (:meth:`~hwbridge.sim.person.Person.face_box_px`) jittered by ``box_jitter`` (position by
  that fraction of the face size, size by the same fraction), standing in for the tracked
  Haar face, instead of running the cascade on every training frame (at 160 x 120 the
  cascade sees no face at all; the runtime pipeline tracks Haar faces on the
  640 x 480 frame).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from hwbridge.perception.gesture import (
    NONE,
    WAVE_LEFT,
    WAVE_RIGHT,
    MotionFeatureParams,
    MotionFeatures,
)
from hwbridge.sim.bodies.create import CreateBody
from hwbridge.sim.camera import SimCamera
from hwbridge.sim.person import Appearance, Person, random_appearance
from hwbridge.sim.robot import LAPTOP_CAMERA_HFOV_RAD
from hwbridge.sim.world import RendererName, SimWorld

__all__ = [
    "DISTANCE_RANGE_M",
    "GestureDataParams",
    "GestureDataset",
    "SimUser",
    "draw_user",
    "draw_users",
    "generate",
]

Vec3 = tuple[float, float, float]

#: distance of a drawn user from the camera robot, metres (uniform)
DISTANCE_RANGE_M = (1.0, 4.0)


@dataclass(frozen=True)
class SimUser:
    """One simulated user (SI units)."""

    user_id: int
    distance_m: float
    bearing_rad: float
    appearance: Appearance
    wave_hz: float
    wave_amplitude_rad: float
    light_direction: Vec3
    #: amplitude of the head movement (the look-at point sways; the body sways sideways by
    #: half as much, in every sequence), metres
    idle_sway_m: float
    idle_sway_hz: float


def draw_user(rng: np.random.Generator, user_id: int) -> SimUser:
    """A random user (the distributions are in the module docstring)."""
    tilt = rng.uniform(0.0, math.radians(35.0))
    az = rng.uniform(-math.pi, math.pi)
    return SimUser(
        user_id=user_id,
        distance_m=float(rng.uniform(DISTANCE_RANGE_M[0], DISTANCE_RANGE_M[1])),
        bearing_rad=float(rng.uniform(-math.radians(10), math.radians(10))),
        appearance=random_appearance(rng),
        wave_hz=float(rng.uniform(1.0, 2.0)),
        wave_amplitude_rad=float(rng.uniform(math.radians(20), math.radians(40))),
        light_direction=(
            math.sin(tilt) * math.cos(az),
            math.sin(tilt) * math.sin(az),
            math.cos(tilt),
        ),
        idle_sway_m=float(rng.uniform(0.0, 0.15)),
        idle_sway_hz=float(rng.uniform(0.2, 0.8)),
    )


def draw_users(seed: int, split: int, n: int) -> list[SimUser]:
    """``n`` users of population ``split`` (0 = training, 1 = held out, ...) from ``seed``.

    User ``i`` of a split depends only on ``(seed, split, i)``, so splits never share a user
    and adding users does not change the earlier ones.
    """
    return [
        draw_user(np.random.default_rng([seed, split, i]), split * 100_000 + i) for i in range(n)
    ]


@dataclass(frozen=True)
class GestureDataParams:
    """How sequences are rendered and sampled.

    Attributes:
        width, height: render size, pixels (default: the feature pipeline's flow width).
        fps_hz: camera rate.
        query_s: times after the wave starts at which a feature vector is taken (the arm
            takes 0.5 s to rise; 1.2-2.0 s gives windows full of waving).
        window_frames: the window lengths ``k`` to compute features for.
        box_jitter: relative jitter of the ground-truth face box (position and size).
        lead_s: frames rendered before the wave starts.
        renderer: the world's renderer.
        features: the feature parameters (``window_frames`` inside is ignored).
    """

    width: int = 160
    height: int = 120
    fps_hz: float = 30.0
    query_s: tuple[float, ...] = (1.2, 1.6, 2.0)
    window_frames: tuple[int, ...] = (30,)
    box_jitter: float = 0.08
    lead_s: float = 0.1
    renderer: RendererName = "auto"
    features: MotionFeatureParams = field(default_factory=MotionFeatureParams)


@dataclass
class GestureDataset:
    """Feature vectors with labels: ``x[k]`` (n, d) per window length ``k``; per row the
    ``label``, ``user`` id, time after the wave started ``t_s`` and the user's distance
    ``distance_m`` (NaN in datasets saved before it was recorded). A row of ``x[k]`` is NaN
    when, at that time, fewer than ``k`` frames had been seen (no decision possible).

    ``out_of_view`` counts query times dropped because the face box was not wholly in the
    image; ``users_without_samples`` counts users who gave no row at all (face never in
    view), so that the users drawn are ``len(set(user)) + users_without_samples``."""

    x: dict[int, npt.NDArray[np.float32]]
    label: npt.NDArray[np.str_]
    user: npt.NDArray[np.int64]
    t_s: npt.NDArray[np.float64]
    distance_m: npt.NDArray[np.float64] | None = None
    out_of_view: int = 0
    users_without_samples: int = 0

    def __post_init__(self) -> None:
        if self.distance_m is None:
            self.distance_m = np.full(len(self.label), np.nan)

    def __len__(self) -> int:
        return len(self.label)

    @property
    def users_drawn(self) -> int:
        """Users rendered (or skipped), with or without rows."""
        return len(set(self.user.tolist())) + self.users_without_samples

    def save(self, path: str) -> None:
        """Write to ``.npz``."""
        arrays: dict[str, npt.NDArray[Any]] = {f"x_{k}": v for k, v in self.x.items()}
        assert self.distance_m is not None
        arrays.update(
            label=self.label,
            user=self.user,
            t_s=self.t_s,
            distance_m=self.distance_m,
            counts=np.asarray([self.out_of_view, self.users_without_samples], np.int64),
        )
        np.savez_compressed(path, **arrays)  # type: ignore[arg-type]

    @classmethod
    def load(cls, path: str) -> GestureDataset:
        """Read what :meth:`save` wrote."""
        with np.load(path, allow_pickle=False) as z:
            x = {int(n[2:]): z[n] for n in z.files if n.startswith("x_")}
            dist = z["distance_m"] if "distance_m" in z.files else None
            counts = z["counts"].tolist() if "counts" in z.files else [0, 0]
            return cls(x, z["label"], z["user"], z["t_s"], dist, int(counts[0]), int(counts[1]))


class _Stage:
    """One world with a Create whose camera is re-made per user (the light changes)."""

    def __init__(self, params: GestureDataParams, seed: int) -> None:
        self.params = params
        self.world = SimWorld(seed=seed, renderer=params.renderer)
        self.body = CreateBody(self.world, name="camera_robot")
        self.steps_per_frame = max(1, round(1.0 / (params.fps_hz * self.world.dt)))

    def close(self) -> None:
        self.world.close()


def _face_in_view(box: tuple[float, float, float] | None, width: int, height: int) -> bool:
    """Whether a ``(u, v, side_px)`` face box lies wholly inside a ``width`` x ``height``
    image (a Haar cascade finds only whole faces)."""
    if box is None:
        return False
    u, v, side = box
    h = 0.5 * side
    return u - h >= 0.0 and v - h >= 0.0 and u + h <= width and v + h <= height


def _sequence(
    stage: _Stage,
    user: SimUser,
    gesture: str,
    rng: np.random.Generator,
    cam: SimCamera,
    person: Person,
) -> tuple[list[dict[int, npt.NDArray[np.float32]]], list[float], int]:
    """Render one sequence; the feature rows, their query times and the number of query
    times dropped because the face was not wholly in view."""
    p = stage.params
    world = stage.world
    kmax = max(p.window_frames)
    mf = MotionFeatures(p.features, fps_hz=p.fps_hz, history_frames=kmax)
    frame_s = stage.steps_per_frame * world.dt
    t0 = world.now() + p.lead_s
    if gesture != NONE:
        side: Literal["left", "right"] = "left" if gesture == WAVE_LEFT else "right"
        person.wave(side, t0, frequency_hz=user.wave_hz, amplitude_rad=user.wave_amplitude_rad)
    cam_pos, _ = cam.pose()
    phase = rng.uniform(0.0, 2.0 * math.pi)
    bx, by, byaw = person.pose()
    lat = (-math.sin(byaw), math.cos(byaw))  # the person's left
    queries = sorted(p.query_s)
    out: list[dict[int, npt.NDArray[np.float32]]] = []
    times: list[float] = []
    qi = 0
    dropped = 0
    while qi < len(queries):
        t = world.now()
        sway = user.idle_sway_m * math.sin(2.0 * math.pi * user.idle_sway_hz * t + phase)
        person.look_at(cam_pos[0], cam_pos[1] + sway, cam_pos[2] + 0.3 * sway)
        body = 0.5 * sway  # weight shifting: the whole body sways sideways
        person.set_pose(bx + body * lat[0], by + body * lat[1], byaw)
        world.step(stage.steps_per_frame)
        mf.update(cam.render())
        rel = world.now() - t0
        if rel + 0.5 * frame_s >= queries[qi]:
            box = person.face_box_px(cam)
            if not _face_in_view(box, p.width, p.height):
                dropped += 1
            else:
                assert box is not None
                u, v, side_px = box
                j = p.box_jitter
                s = side_px * (1.0 + j * rng.uniform(-1.0, 1.0))
                u += j * side_px * rng.uniform(-1.0, 1.0)
                v += j * side_px * rng.uniform(-1.0, 1.0)
                fb = (u - 0.5 * s, v - 0.5 * s, s, s)
                feats = {}
                for k in p.window_frames:
                    f = mf.features(fb, k=k, image_width=p.width)
                    # NaN: the window is not full yet (a recogniser decides nothing)
                    nan = np.full(p.features.n_features, np.nan, np.float32)
                    feats[k] = nan if f is None else f
                if any(np.isfinite(f[0]) for f in feats.values()):
                    out.append(feats)
                    times.append(queries[qi])
            qi += 1
    person.stop_waving(world.now())
    person.set_pose(bx, by, byaw)
    world.step(round(0.6 / world.dt))  # let the arm come down before the next sequence
    return out, times, dropped


def generate(
    users: Sequence[SimUser],
    params: GestureDataParams | None = None,
    *,
    seed: int = 0,
    gestures: Sequence[str] = (WAVE_LEFT, WAVE_RIGHT, NONE),
    progress: Callable[[int, int], None] | None = None,
) -> GestureDataset:
    """Render every user doing every gesture and compute the features.

    Deterministic for given users, params and seed on a given renderer.
    ``progress(done, total)`` is called after each user.
    """
    p = params or GestureDataParams()
    stage = _Stage(p, seed)
    xs: dict[int, list[npt.NDArray[np.float32]]] = {k: [] for k in p.window_frames}
    labels: list[str] = []
    ids: list[int] = []
    ts: list[float] = []
    dists: list[float] = []
    out_of_view = 0
    skipped_users = 0
    try:
        for n, user in enumerate(users):
            rng = np.random.default_rng([seed, 7, user.user_id])
            cam = SimCamera(
                stage.world,
                stage.body.camera_mount,
                width=p.width,
                height=p.height,
                hfov_rad=LAPTOP_CAMERA_HFOV_RAD,
                rate_hz=p.fps_hz,
                light_direction=user.light_direction,
            )
            x = user.distance_m * math.cos(user.bearing_rad)
            y = user.distance_m * math.sin(user.bearing_rad)
            person = Person(
                stage.world,
                x,
                y,
                math.atan2(-y, -x),
                appearance=user.appearance,
                name=f"user{user.user_id}",
            )
            try:
                cam_pos, _ = cam.pose()
                person.look_at(*cam_pos)
                if not _face_in_view(person.face_box_px(cam), p.width, p.height):
                    # too close for this height: the face is above the frame, no decision
                    # is ever taken at run time, so nothing to learn (counted, not rendered)
                    skipped_users += 1
                    out_of_view += len(gestures) * len(p.query_s)
                    todo: Sequence[str] = ()
                else:
                    todo = gestures
                for g in todo:
                    feats, times, dropped = _sequence(stage, user, g, rng, cam, person)
                    out_of_view += dropped
                    for f, t in zip(feats, times, strict=True):
                        for k in p.window_frames:
                            xs[k].append(f[k])
                        labels.append(g)
                        ids.append(user.user_id)
                        ts.append(t)
                        dists.append(user.distance_m)
            finally:
                person.remove()
                cam.close()
            if progress is not None:
                progress(n + 1, len(users))
    finally:
        stage.close()
    d = p.features.n_features
    return GestureDataset(
        {k: np.asarray(v, dtype=np.float32).reshape(-1, d) for k, v in xs.items()},
        np.asarray(labels, dtype=np.str_),
        np.asarray(ids, dtype=np.int64),
        np.asarray(ts, dtype=np.float64),
        np.asarray(dists, dtype=np.float64),
        out_of_view=out_of_view,
        users_without_samples=skipped_users,
    )
