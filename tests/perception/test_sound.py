"""Sound observer: power threshold, loudest source, latch expiry (paper 2 s / code 5 s)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hwbridge.errors import InvalidCommand
from hwbridge.perception.sound import SoundObserver, SoundParams
from hwbridge.types import Pose2D, SoundSource, SoundSources


def frame(stamp_s: float, *sources: tuple[float, float]) -> SoundSources:
    return SoundSources(stamp_s, tuple(SoundSource(a, p, i) for i, (a, p) in enumerate(sources)))


def test_threshold_and_loudest() -> None:
    obs = SoundObserver()
    assert obs.observe(frame(0.0, (0.5, 30.0))) == []  # strictly above 30
    out = obs.observe(frame(0.1, (0.5, 31.0), (-1.0, 40.0), (2.0, 12.0)))
    assert [(o.bearing_rad, o.power, o.latched) for o in out] == [(-1.0, 40.0, False)]
    every = SoundObserver(SoundParams(loudest_only=False)).observe(
        frame(0.0, (0.5, 31.0), (-1.0, 40.0), (2.0, 12.0))
    )
    assert sorted(o.bearing_rad for o in every) == [-1.0, 0.5]


@pytest.mark.parametrize("latch_s", [2.0, 5.0])
def test_latch_repeats_until_expiry(latch_s: float) -> None:
    obs = SoundObserver(SoundParams(latch_s=latch_s))
    assert obs.observe(frame(10.0, (0.3, 50.0)))[0].latched is False
    for t in (10.2, 11.0, 10.0 + latch_s):
        (o,) = obs.observe(frame(t, (1.0, 5.0)))  # only a weak source: latched
        assert o.latched and o.bearing_rad == pytest.approx(0.3) and o.measured_stamp_s == 10.0
    assert obs.observe(frame(10.0 + latch_s + 0.05)) == []
    assert obs.observe(frame(10.0 + latch_s + 0.1)) == []  # stays expired


def test_default_latch_is_the_papers_two_seconds() -> None:
    obs = SoundObserver()
    assert obs.params.latch_s == 2.0
    obs.observe(frame(0.0, (0.3, 50.0)))
    assert obs.observe(frame(1.9)) and not obs.observe(frame(2.1))


def test_new_source_replaces_the_latch() -> None:
    obs = SoundObserver()
    obs.observe(frame(0.0, (0.3, 50.0)))
    obs.observe(frame(1.5, (-0.7, 45.0)))
    (o,) = obs.observe(frame(3.0))  # 1.5 s after the second call: still latched
    assert o.bearing_rad == pytest.approx(-0.7) and o.latched


def test_latched_direction_stays_fixed_in_the_world_while_the_robot_turns() -> None:
    obs = SoundObserver()
    obs.observe(frame(0.0, (0.5, 50.0)), Pose2D(1.0, 2.0, 0.2))
    (o,) = obs.observe(frame(1.0), Pose2D(1.0, 2.0, 0.6))  # turned 0.4 rad left
    assert o.bearing_rad == pytest.approx(0.1)


def test_mount_yaw_and_reset() -> None:
    obs = SoundObserver(SoundParams(sensor_mount=Pose2D(0.0, 0.0, math.pi)))
    (o,) = obs.observe(frame(0.0, (0.5, 50.0)))
    assert o.bearing_rad == pytest.approx(0.5 - math.pi)
    obs.reset()
    assert obs.observe(frame(0.5)) == []
    with pytest.raises(InvalidCommand):
        SoundParams(latch_s=-1.0)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(0.0, 0.5),
            st.lists(st.tuples(st.floats(-4.0, 4.0), st.floats(0.0, 60.0)), max_size=3),
        ),
        max_size=30,
    )
)
def test_never_older_than_the_latch(steps: list[tuple[float, list[tuple[float, float]]]]) -> None:
    obs = SoundObserver()
    t = 0.0
    for dt, srcs in steps:
        t += dt
        for o in obs.observe(frame(t, *srcs)):
            assert 0.0 <= t - o.measured_stamp_s <= obs.params.latch_s
            assert o.power > obs.params.power_threshold
            assert -math.pi <= o.bearing_rad < math.pi


def test_non_finite_sources_are_ignored() -> None:
    obs = SoundObserver()
    out = obs.observe(frame(0.0, (math.nan, 90.0), (0.2, math.nan), (0.4, 35.0)))
    assert [o.bearing_rad for o in out] == [pytest.approx(0.4)]


# -- the linear array's front/back mirror ---------------------------------------------------


def test_a_source_behind_the_kinect_gives_both_candidates() -> None:
    """Our MUSIC reports a talker at 150 deg (behind) at her front image, 30 deg; the
    observation carries both candidates: 30 deg and its mirror about the array's y axis."""
    obs = SoundObserver()
    (o,) = obs.observe(frame(0.0, (math.radians(30.0), 50.0)), Pose2D())
    assert o.bearing_rad == pytest.approx(math.radians(30.0))
    assert o.mirror_rad == pytest.approx(math.radians(150.0))
    assert o.candidates_rad == pytest.approx((math.radians(30.0), math.radians(150.0)))
    assert o.refuted_rad == ()
    # the seed's Kalman-filter path: the reported azimuth only
    (r,) = SoundObserver(SoundParams(mirror="reported")).observe(frame(0.0, (0.5, 50.0)))
    assert r.mirror_rad is None
    # an array that is not linear has no mirror; near the axis the two are one direction
    (c,) = SoundObserver(SoundParams(array_axis_rad=None)).observe(frame(0.0, (0.5, 50.0)))
    assert c.mirror_rad is None
    (e,) = SoundObserver().observe(frame(0.0, (math.radians(85.0), 50.0)))
    assert e.mirror_rad is None


def test_a_turn_resolves_a_source_behind() -> None:
    """A talker stays at odometry-frame 150 deg. Heading 0: heard at 30 deg (image) or 150.
    After a 30 deg turn she is at 120 deg robot frame, reported at her image 60 deg: the
    candidates are 60 and 120 deg, i.e. 90 and 150 deg in the odometry frame; 150 deg is in
    both observations, so she is at 120 deg (robot frame) and the images are refuted."""
    obs = SoundObserver()
    (o1,) = obs.observe(frame(0.0, (math.radians(30.0), 50.0)), Pose2D(0.0, 0.0, 0.0))
    assert o1.mirror_rad is not None
    (o2,) = obs.observe(frame(1.0, (math.radians(60.0), 50.0)), Pose2D(0.0, 0.0, math.radians(30)))
    assert o2.mirror_rad is None
    assert o2.bearing_rad == pytest.approx(math.radians(120.0))
    # refuted (robot frame): this frame's image (60 deg) and the first one's (30 deg odometry
    # frame = 0 deg now)
    assert sorted(o2.refuted_rad) == pytest.approx([0.0, math.radians(60.0)], abs=1e-9)
    # remembered: heard again without turning further, she is still resolved
    (o3,) = obs.observe(frame(2.0, (math.radians(60.0), 50.0)), Pose2D(0.0, 0.0, math.radians(30)))
    assert o3.mirror_rad is None and o3.bearing_rad == pytest.approx(math.radians(120.0))
    # and the latch holds her (not her image) fixed in the world while the robot turns
    (o4,) = obs.observe(frame(2.5), Pose2D(0.0, 0.0, math.radians(50)))
    assert o4.latched and o4.bearing_rad == pytest.approx(math.radians(100.0))


def test_a_source_in_front_resolves_to_the_front() -> None:
    obs = SoundObserver()
    obs.observe(frame(0.0, (math.radians(20.0), 50.0)), Pose2D(0.0, 0.0, 0.0))
    (o,) = obs.observe(frame(0.5, (math.radians(0.0), 50.0)), Pose2D(0.0, 0.0, math.radians(20)))
    assert o.mirror_rad is None and o.bearing_rad == pytest.approx(0.0)


def test_another_talker_near_a_resolved_callers_old_image_stays_ambiguous() -> None:
    """Exp D, user 19 of seed 0: the caller stands at odometry-frame 9.7 deg. Heard from
    heading 29.4 deg (array axis 119.4 deg) her candidates are 9.7 and -130.9 deg; heard again
    from heading 8.6 deg she resolves to 9.7. Then a chatting bystander at -39.7 deg speaks:
    her candidates from heading 8.6 are -39.7 and -123.1 deg, and -123.1 lies 7.8 deg from the
    caller's *old image*. That image is explained (the caller is resolved at 9.7), so it is no
    evidence of a source there: the chat stays ambiguous, and neither it nor the caller is
    refuted (an old image counted as a vote resolved the chat to its image and refuted the
    chat's real direction and the caller's)."""
    d = math.radians
    obs = SoundObserver()
    (u1,) = obs.observe(frame(0.0, (d(9.7 - 29.4), 50.0)), Pose2D(0.0, 0.0, d(29.4)))
    assert u1.mirror_rad is not None
    (u2,) = obs.observe(frame(1.0, (d(9.7 - 8.6), 50.0)), Pose2D(0.0, 0.0, d(8.6)))
    assert u2.mirror_rad is None and u2.bearing_rad == pytest.approx(d(1.1))
    (c,) = obs.observe(frame(1.5, (d(-39.7 - 8.6), 50.0)), Pose2D(0.0, 0.0, d(8.6)))
    assert c.bearing_rad == pytest.approx(d(-48.3))
    assert c.mirror_rad == pytest.approx(d(-131.7))
    assert c.refuted_rad == ()
    (u3,) = obs.observe(frame(2.0, (d(9.7 - 8.6), 50.0)), Pose2D(0.0, 0.0, d(8.6)))
    assert u3.mirror_rad is None and u3.bearing_rad == pytest.approx(d(1.1))


def test_without_a_turn_nothing_resolves_and_memory_expires() -> None:
    obs = SoundObserver(SoundParams(resolve_memory_s=3.0))
    for t in (0.0, 0.5, 1.0):  # standing still: both candidates every time
        (o,) = obs.observe(frame(t, (0.5, 50.0)), Pose2D())
        assert o.mirror_rad is not None
    # a 30 deg turn 4 s later: the old observations are forgotten, still ambiguous
    (o,) = obs.observe(frame(5.0, (0.5, 50.0)), Pose2D(0.0, 0.0, math.radians(30)))
    assert o.mirror_rad is not None
    with pytest.raises(InvalidCommand):
        SoundParams(mirror="guess")  # type: ignore[arg-type]
