"""FindCaller on a kinematic Husky with scripted cues: approach, stop at 2 m, happy/sad sounds,
sweeping, turning away, obstacle stop; RenderedCues' freshness and rates."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from hwbridge.behaviours.find_caller import (
    HAPPY_SONG,
    SAD_SONG,
    FindCaller,
    FindCallerParams,
    State,
)
from hwbridge.clock import Clock
from hwbridge.devices import Camera, RangeSensor, SoundLocalizer, Speaker
from hwbridge.fake import open_fake
from hwbridge.perception.cues import CueMode, Cues
from hwbridge.perception.cues_rendered import SIM_HUSKY_MOUNTS, RenderedCueParams, RenderedCues
from hwbridge.perception.legs import LegDetection
from hwbridge.perception.sound import SoundBearing
from hwbridge.perception.torso import BoundingBox, TorsoDetection
from hwbridge.robot import Robot
from hwbridge.runner import run
from hwbridge.types import Image, LaserScan, Pose2D, Song, SoundSource, SoundSources
from tests.perception.people import scene
from tests.perception.scans import cast


class FakeSpeaker(Speaker):
    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self.played: list[tuple[float, Song]] = []

    def play(self, song: Song) -> None:
        self.played.append((self.clock.now(), song))

    def is_playing(self) -> bool:
        if not self.played:
            return False
        t, s = self.played[-1]
        return self.clock.now() < t + s.duration_s


class FixedScan(RangeSensor):
    def __init__(self, scan: LaserScan | None) -> None:
        self.scan = scan

    def latest(self) -> LaserScan | None:
        return self.scan


class ScriptedCues:
    """Cues of one person at a world point, computed from the fake robot's (exact) odometry."""

    mode: CueMode = "modelled"

    def __init__(
        self,
        xy: tuple[float, float],
        legs: bool = True,
        torso: bool = True,
        sound: Callable[[float], bool] = lambda t: True,
    ) -> None:
        self.xy, self.legs, self.torso, self.sound = xy, legs, torso, sound
        self.ticks = 0

    def observe(self, robot: Robot, now_s: float) -> Cues:
        p = robot.drive.odometry().pose
        dx, dy = self.xy[0] - p.x_m, self.xy[1] - p.y_m
        c, s = math.cos(p.theta_rad), math.sin(p.theta_rad)
        x, y = c * dx + s * dy, -s * dx + c * dy
        r, b = math.hypot(x, y), math.atan2(y, x)
        self.ticks += 1
        legs = (LegDetection(r, b, x, y, "person", "merged_pair", 0.3),) if self.legs else ()
        torsos = ()
        if self.torso and abs(b) < math.radians(31.0) and self.ticks % 2 == 0:
            torsos = (TorsoDetection(BoundingBox(0, 0, 10, 10), 1.0, r, b),)
        sounds = (SoundBearing(b, 40.0, now_s),) if self.sound(now_s) else ()
        return Cues(now_s, legs, torsos, sounds)


def husky(scan: LaserScan | None = None) -> tuple[Robot, FakeSpeaker]:
    fake = open_fake("husky")
    spk = FakeSpeaker(fake.clock)
    devices = {"drive": fake.drive, "speaker": spk, "ranges": FixedScan(scan)}
    return Robot("husky", "husky", "fake", fake.clock, devices), spk


def pose(robot: Robot) -> Pose2D:
    return robot.drive.odometry().pose


def test_approaches_a_calling_person_and_stops_2m_away_with_the_happy_sound() -> None:
    person = (6.0, 2.0)
    robot, spk = husky()
    beh = FindCaller(ScriptedCues(person), FindCallerParams(finish_on="arrival"))
    res = run([(robot, beh)], rate_hz=10.0, duration_s=40.0)
    assert res.all_finished
    p = pose(robot)
    dist = math.hypot(person[0] - p.x_m, person[1] - p.y_m)
    assert 2.0 <= dist <= 2.0 + FindCallerParams().stop_tolerance_m + 0.1
    bearing = math.atan2(person[1] - p.y_m, person[0] - p.x_m) - p.theta_rad
    assert abs(math.degrees(bearing)) < 5.0
    assert [s.name for _, s in spk.played] == [HAPPY_SONG.name]
    kinds = [e.kind for e in beh.events]
    assert kinds == ["arrived"]
    ev = beh.events[0]
    assert math.hypot(ev.x_m - person[0], ev.y_m - person[1]) < 0.3
    # all three modalities were strong at the winning cell
    assert min(ev.cues["leg"], ev.cues["torso"], ev.cues["sound"]) > 0.5
    # it drove there: the first cycles approached, none swept after the first target
    states = [c.state for c in beh.cycles]
    assert State.APPROACH in states


def test_engages_when_the_person_answers() -> None:
    robot, spk = husky()
    beh = FindCaller(ScriptedCues((5.0, 0.0)), FindCallerParams(finish_on="engaged"))
    res = run([(robot, beh)], rate_hz=10.0, duration_s=40.0)
    assert res.all_finished
    assert [e.kind for e in beh.events] == ["arrived", "engaged"]
    assert [s.name for _, s in spk.played] == ["happy"]


def test_sweeps_in_place_when_no_cell_passes_the_threshold() -> None:
    # legs alone (weight 2 of 9) never pass the enough-evidence threshold
    robot, spk = husky()
    p = FindCallerParams()
    beh = FindCaller(ScriptedCues((4.0, 0.0), torso=False, sound=lambda t: False), p)
    run([(robot, beh)], rate_hz=10.0, duration_s=4.0)
    end = pose(robot)
    assert math.hypot(end.x_m, end.y_m) < 1e-6  # never drove
    turned = (end.theta_rad - 0.0) % (2 * math.pi)
    assert turned == pytest.approx(p.sweep_rate_rad_s * 4.0, abs=0.15)
    assert {c.state for c in beh.cycles} == {State.SWEEP}
    assert not beh.events and not spk.played


def test_gives_up_with_the_sad_sound_and_turns_away_when_nobody_responds() -> None:
    # a silent bystander facing the robot: legs + torso pass the threshold, no sound answers
    person = (4.5, 0.0)
    robot, spk = husky()
    p = FindCallerParams()
    beh = FindCaller(ScriptedCues(person, sound=lambda t: False), p)
    run([(robot, beh)], rate_hz=10.0, duration_s=25.0)
    kinds = [e.kind for e in beh.events]
    assert kinds[:2] == ["arrived", "gave_up"]
    arrived, gave_up = beh.events[0], beh.events[1]
    assert gave_up.t_s - arrived.t_s == pytest.approx(p.response_timeout_s, abs=0.25)
    assert [s.name for _, s in spk.played][:2] == [HAPPY_SONG.name, SAD_SONG.name]
    # it turned away and did not come back to the rejected person within reject_s
    assert kinds.count("arrived") == 1
    assert any(c.state is State.TURN_AWAY for c in beh.cycles)
    assert beh.cycles[-1].state is State.SWEEP


def test_a_latched_or_off_bearing_sound_is_not_a_response() -> None:
    robot, _ = husky()

    class OffBearing(ScriptedCues):
        def observe(self, robot: Robot, now_s: float) -> Cues:
            c = super().observe(robot, now_s)
            sounds = tuple(SoundBearing(s.bearing_rad + 1.0, 40.0, now_s) for s in c.sounds)
            return Cues(now_s, c.legs, c.torsos, sounds)

    # the sound cone 57° off the person: legs + torso bring the robot; the sound never answers
    beh = FindCaller(OffBearing((4.5, 0.0)), FindCallerParams(finish_on="engaged"))
    run([(robot, beh)], rate_hz=10.0, duration_s=20.0)
    assert "arrived" in [e.kind for e in beh.events]
    assert "engaged" not in [e.kind for e in beh.events]


def test_stops_forward_motion_for_an_obstacle_in_the_corridor() -> None:
    # a wall 0.4 m in front of the Husky's front (laser frame: x = 0.9 - 0.41 m)
    lx = 0.9 - SIM_HUSKY_MOUNTS.laser.x_m
    scan = cast(walls=[((lx, -1.0), (lx, 1.0))])
    robot, _ = husky(scan)
    beh = FindCaller(ScriptedCues((6.0, 0.0)), FindCallerParams())
    run([(robot, beh)], rate_hz=10.0, duration_s=5.0)
    end = pose(robot)
    assert abs(end.x_m) < 1e-6
    assert beh.state is State.APPROACH
    # the same robot without the wall drives
    robot2, _ = husky(cast(walls=[((5.0, -1.0), (5.0, 1.0))]))
    beh2 = FindCaller(ScriptedCues((6.0, 0.0)), FindCallerParams())
    run([(robot2, beh2)], rate_hz=10.0, duration_s=5.0)
    assert pose(robot2).x_m > 0.5


def test_params_are_checked() -> None:
    from hwbridge.errors import InvalidCommand

    with pytest.raises(InvalidCommand):
        FindCallerParams(stop_distance_m=0.0)
    with pytest.raises(InvalidCommand):
        FindCallerParams(min_speed_m_s=2.0)


# -- RenderedCues ---------------------------------------------------------------------------------
class FixedCamera(Camera):
    def __init__(self, image: Image) -> None:
        self.image = image

    def latest(self) -> Image | None:
        return self.image


class FixedSound(SoundLocalizer):
    def __init__(self, frame: SoundSources) -> None:
        self.frame = frame

    def latest(self) -> SoundSources | None:
        return self.frame


def test_rendered_cues_return_each_sample_once_and_rate_limit_hog() -> None:
    fake = open_fake("husky")
    fov = math.radians(57.0)
    focal = 320.0 / math.tan(0.5 * fov)
    # a person 4 m ahead: legs 0.1 m either side of the axis, a drawn body for HOG
    legs = [(4.0, s * 0.1, 0.06) for s in (-1, 1)]  # laser frame
    scan_dev = FixedScan(cast(circles=legs, noise_m=0.002))
    cam = FixedCamera(Image(0.0, scene([(320.0, 40.0, focal * 1.7 / 4.0)]), fov))
    snd = FixedSound(SoundSources(0.0, (SoundSource(0.1, 40.0),)))
    robot = Robot(
        "h",
        "husky",
        "fake",
        fake.clock,
        {"drive": fake.drive, "ranges": scan_dev, "camera": cam, "sound": snd},
    )
    cues = RenderedCues(RenderedCueParams(mounts=SIM_HUSKY_MOUNTS))
    first = cues.observe(robot, 0.0)
    assert first.legs and first.torsos and first.sounds
    assert abs(first.torsos[0].bearing_rad) < math.radians(2.0)
    assert first.sounds[0].bearing_rad == pytest.approx(0.1)
    # the same samples again: nothing fresh
    again = cues.observe(robot, 0.5)
    assert not again.legs and not again.torsos and not again.sounds
    # new samples: legs and sound at once, HOG only after 1/5 s
    assert scan_dev.scan is not None
    scan_dev.scan = LaserScan(
        0.55,
        scan_dev.scan.angle_min_rad,
        scan_dev.scan.angle_increment_rad,
        scan_dev.scan.ranges_m,
        scan_dev.scan.range_min_m,
        scan_dev.scan.range_max_m,
    )
    cam.image = Image(0.55, cam.image.data, fov)
    snd.frame = SoundSources(0.55, ())  # no source: the latch repeats the last direction
    third = cues.observe(robot, 0.55)
    assert third.legs and third.torsos
    assert third.sounds and third.sounds[0].latched
    cam.image = Image(0.6, cam.image.data, fov)
    assert not cues.observe(robot, 0.6).torsos  # 0.05 s after the last HOG run
    cam.image = Image(0.8, cam.image.data, fov)
    assert cues.observe(robot, 0.8).torsos
    assert cues.counts == {"scans": 2, "frames": 3, "sound_frames": 2}


def test_rendered_cues_without_sensors_yield_nothing() -> None:
    fake = open_fake("husky")
    cues = RenderedCues()
    c = cues.observe(fake, 1.0)
    assert c == Cues(1.0)
    assert np.isfinite(c.stamp_s)


# -- several people ------------------------------------------------------------------------------
class Crowd:
    """Scripted cues of several people: each a world position over time and which cues they
    give (the sound bearing of the first sounding one, as the loudest-only observer would)."""

    mode: CueMode = "modelled"

    def __init__(
        self,
        people: list[tuple[Callable[[float], tuple[float, float]], bool, bool, bool]],
    ) -> None:
        self.people = people  # (position(t), legs, torso, sound)

    def observe(self, robot: Robot, now_s: float) -> Cues:
        p = robot.drive.odometry().pose
        c, s = math.cos(p.theta_rad), math.sin(p.theta_rad)
        legs, torsos, sounds = [], [], []
        for where, leg, torso, sound in self.people:
            wx, wy = where(now_s)
            dx, dy = wx - p.x_m, wy - p.y_m
            x, y = c * dx + s * dy, -s * dx + c * dy
            r, b = math.hypot(x, y), math.atan2(y, x)
            if leg:
                legs.append(LegDetection(r, b, x, y, "person", "merged_pair", 0.3))
            if torso and abs(b) < math.radians(31.0):
                torsos.append(TorsoDetection(BoundingBox(0, 0, 10, 10), 1.0, r, b))
            if sound and not sounds:
                sounds.append(SoundBearing(b, 40.0, now_s))
        return Cues(now_s, tuple(legs), tuple(torsos), tuple(sounds))


def test_a_rejected_person_who_walks_away_stays_rejected() -> None:
    # a silent bystander facing the robot (legs + torso pass the threshold) is approached and
    # given up on; 2 s after the robot stopped (while it waits for a response) she walks 3 m
    # sideways at 0.5 m/s, out of the place it gives up on. The laser keeps tracking her, so
    # the robot does not approach her again within reject_s.
    p = FindCallerParams()
    t_walk: list[float] = []

    def where(t: float) -> tuple[float, float]:
        if not t_walk:
            return 4.5, 0.0
        return 4.5, -min(3.0, 0.5 * max(0.0, t - t_walk[0]))

    robot, _ = husky()
    beh = FindCaller(Crowd([(where, True, True, False)]), p)

    class Watch:
        requires = ("drive",)

        def step(self, robot: Robot, now_s: float) -> bool:
            if not t_walk and any(e.kind == "arrived" for e in beh.events):
                t_walk.append(now_s + 2.0)
            return beh.step(robot, now_s)

        def start(self, robot: Robot, now_s: float) -> None:
            beh.start(robot, now_s)

    run([(robot, Watch())], rate_hz=10.0, duration_s=32.0)
    kinds = [e.kind for e in beh.events]
    assert kinds[:2] == ["arrived", "gave_up"]
    assert beh.events[1].t_s + p.reject_s > 32.0  # the whole run is inside reject_s
    assert kinds.count("arrived") == 1, kinds
    # she was seen again (the robot swept past her) and ignored, not lost
    assert t_walk and any(c.n_legs for c in beh.cycles if c.t_s > t_walk[0] + 6.0)


def test_the_bearing_snap_skips_someone_already_within_the_stop_distance() -> None:
    # evidence with torso and sound but no legs 5 m ahead; a silent person's legs at 1.8 m on
    # the same bearing (back to the robot: no torso). The snap must not "arrive" at the near
    # person at once: it approaches the evidence.
    far = (5.0, 0.1)
    near = (1.8, 0.0)
    robot, _ = husky()
    crowd = Crowd([(lambda t: far, False, True, True), (lambda t: near, True, False, False)])
    beh = FindCaller(crowd, FindCallerParams(finish_on="arrival"))
    run([(robot, beh)], rate_hz=10.0, duration_s=20.0)
    ev = [e for e in beh.events if e.kind == "arrived"]
    assert ev, [c.state for c in beh.cycles][:20]
    assert ev[0].t_s > 1.0
    assert math.hypot(ev[0].x_m - near[0], ev[0].y_m - near[1]) > 2.0
    assert pose(robot).x_m > 1.5  # it drove toward the evidence


def test_no_happy_sound_where_nobody_is_any_more() -> None:
    # a caller 4 m ahead is seen for 1.5 s, then leaves the sensors' view (Exp C: a person
    # walks off while the robot approaches). The target hold carries her cell for 5 s, long
    # enough for the robot to reach 2 m from it; nobody is there, so no happy sound: an
    # "empty" event, and that place is not approached again while the hold could return it.
    class Leaves(ScriptedCues):
        def observe(self, robot: Robot, now_s: float) -> Cues:
            return super().observe(robot, now_s) if now_s < 1.5 else Cues(now_s)

    robot, spk = husky()
    beh = FindCaller(Leaves((4.0, 0.0)), FindCallerParams())
    run([(robot, beh)], rate_hz=10.0, duration_s=12.0)
    kinds = [e.kind for e in beh.events]
    assert "arrived" not in kinds and spk.played == [], kinds
    assert kinds == ["empty"]
    # it did drive there (the stop was reached, not skipped)
    assert pose(robot).x_m > 1.5
    assert beh.state is State.SWEEP


def test_a_lone_false_leg_detection_is_not_a_person_at_the_stop() -> None:
    # As above, the caller 4 m ahead leaves the sensors' view at 1.5 s and the target hold
    # carries her cell. From 4 s (her sound's latch and track have gone) the laser reports a
    # false positive near that cell now and then, each one alone (0.5 m to either side in
    # turn, 2.4 s apart: each makes a new track that the bank carries for 4 missed cycles).
    # Such a track is not a person: no snap to it, no happy sound beside it.
    class Clutter(ScriptedCues):
        def observe(self, robot: Robot, now_s: float) -> Cues:
            if now_s < 1.5:
                return super().observe(robot, now_s)
            k = round((now_s - 4.0) / 1.2, 6)
            if now_s < 4.0 or k != int(k):
                return Cues(now_s)
            p = robot.drive.odometry().pose
            wx, wy = 4.0, 0.5 if int(k) % 2 == 0 else -0.5
            dx, dy = wx - p.x_m, wy - p.y_m
            c, s = math.cos(p.theta_rad), math.sin(p.theta_rad)
            x, y = c * dx + s * dy, -s * dx + c * dy
            fp = LegDetection(math.hypot(x, y), math.atan2(y, x), x, y, "leg", "arc", 0.12)
            return Cues(now_s, (fp,))

    robot, spk = husky()
    beh = FindCaller(Clutter((4.0, 0.0)), FindCallerParams())
    run([(robot, beh)], rate_hz=10.0, duration_s=12.0)
    assert any(c.n_legs for c in beh.cycles if c.t_s > 4.0)  # the clutter was seen
    kinds = [e.kind for e in beh.events]
    assert "arrived" not in kinds and spk.played == [], kinds
    assert kinds[:1] == ["empty"]


class MirrorScene:
    """A silent bystander 5 m dead ahead, side-on (legs; HOG misses him) and the caller 5 m
    behind, 170° off the start heading, facing the robot. The Kinect's linear array hears
    her call (1.2 s every 3 s) at its front image, 10° (a real :class:`SoundObserver` makes
    the observations); the laser sees legs within ±135°, the camera torsos within ±31°."""

    mode: CueMode = "modelled"
    bystander = (5.0, 0.0)
    caller = (5.0 * math.cos(math.radians(170)), 5.0 * math.sin(math.radians(170)))

    def __init__(self) -> None:
        from hwbridge.perception.sound import SoundObserver, SoundParams

        self.obs = SoundObserver(SoundParams(power_threshold=12.0))
        self.next_sound_s = 0.0

    def observe(self, robot: Robot, now_s: float) -> Cues:
        p = robot.drive.odometry().pose
        c, s = math.cos(p.theta_rad), math.sin(p.theta_rad)
        legs, torsos, seen = [], [], {}
        for name, (px, py) in (("by", self.bystander), ("caller", self.caller)):
            dx, dy = px - p.x_m, py - p.y_m
            x, y = c * dx + s * dy, -s * dx + c * dy
            r, b = math.hypot(x, y), math.atan2(y, x)
            seen[name] = b
            if abs(b) <= math.radians(135.0):
                legs.append(LegDetection(r, b, x, y, "person", "merged_pair", 0.3))
            if name == "caller" and abs(b) < math.radians(31.0):
                torsos.append(TorsoDetection(BoundingBox(0, 0, 10, 10), 1.0, r, b))
        sounds: tuple[SoundBearing, ...] = ()
        if now_s + 1e-9 >= self.next_sound_s:
            self.next_sound_s = now_s + 0.25
            b = seen["caller"]
            calling = now_s % 3.0 < 1.2
            image = math.copysign(math.pi - abs(b), b) if abs(b) > 0.5 * math.pi else b
            src = (SoundSource(image, 20.0),) if calling else ()
            sounds = tuple(self.obs.observe(SoundSources(now_s, src), p))
        return Cues(now_s, tuple(legs), tuple(torsos), sounds)


@pytest.mark.parametrize("check", [True, False])
def test_the_mirror_check_turns_and_finds_the_caller_behind(check: bool) -> None:
    """Dead behind, the caller's front image falls on the bystander ahead: legs + sound pass
    the threshold there (0.67), her cone alone does not (0.44). The mirror check turns the
    robot 20° before it drives: her next call resolves the mirror, the bystander's sound is
    refuted (legs alone, 0.22), and the robot sweeps round to her. Without the check it
    drives straight to the bystander (its heading never changes enough to resolve)."""
    robot, _ = husky()
    params = FindCallerParams(
        finish_on="arrival", resolve_mirror_turn_rad=math.radians(20.0) if check else 0.0
    )
    beh = FindCaller(MirrorScene(), params)
    res = run([(robot, beh)], rate_hz=10.0, duration_s=60.0)
    assert res.all_finished
    (ev,) = [e for e in beh.events if e.kind == "arrived"]
    who = MirrorScene.caller if check else MirrorScene.bystander
    assert math.hypot(ev.x_m - who[0], ev.y_m - who[1]) < 0.5
