"""Track banks: gating, association, merging, deletion timing, hold, odometry compensation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hwbridge.errors import InvalidCommand
from hwbridge.perception.tracks import (
    LEG_TRACKS,
    LEG_TRACKS_SEED_CODE,
    SOUND_TRACKS,
    TORSO_TRACKS,
    TORSO_TRACKS_SEED_CODE,
    TrackBank,
    TrackParams,
)
from hwbridge.types import Pose2D

DT = 0.2  # the seed's 5 Hz cycle
DEG = math.radians(1.0)


def test_seed_table() -> None:
    assert (LEG_TRACKS.q_range_m2, LEG_TRACKS.q_bearing_rad2) == (0.1, DEG)
    assert (LEG_TRACKS.gate_metric, LEG_TRACKS.gate, LEG_TRACKS.merge_distance) == (
        "euclidean",
        1.0,
        1.0,
    )
    assert (LEG_TRACKS.delete_range_var_m2, LEG_TRACKS.delete_bearing_var_rad2) == (0.5, 5 * DEG)
    assert (TORSO_TRACKS.q_range_m2, TORSO_TRACKS.gate, TORSO_TRACKS.delete_range_var_m2) == (
        2.0,
        10 * DEG,
        5.0,
    )
    assert (SOUND_TRACKS.q_range_m2, SOUND_TRACKS.gate, SOUND_TRACKS.delete_range_var_m2) == (
        7.0,
        30 * DEG,
        35.0,
    )
    for p in (LEG_TRACKS, TORSO_TRACKS, SOUND_TRACKS):
        assert p.initial_variance == 1e-6 and np.array_equal(p.q, p.r)
        assert p.motion_model == "exact"
        assert p.hold_s == 0.0  # the paper: predict only (the seed code's 1 s: *_SEED_CODE)


def test_new_track_then_steady_state_variance() -> None:
    bank = TrackBank(LEG_TRACKS)
    (t,) = bank.update(0.0, [(3.0, 0.1)])
    assert (t.range_m, t.bearing_rad) == pytest.approx((3.0, 0.1))
    # Created at 1e-6, predicted (+Q) and corrected with R = Q: about Q/2.
    assert t.covariance[0, 0] == pytest.approx(0.05, rel=1e-3)
    for k in range(1, 30):
        (t,) = bank.update(k * DT, [(3.0, 0.1)])
    golden = (math.sqrt(5) - 1) / 2  # steady state of P = (P + q) q / (P + 2 q): 0.618 q
    assert t.covariance[0, 0] == pytest.approx(golden * 0.1, rel=1e-4)
    assert t.covariance[1, 1] == pytest.approx(golden * DEG, rel=1e-4)
    assert t.covariance[0, 1] == 0.0  # diagonal kept, as the seed


@pytest.mark.parametrize(
    ("params", "survives"), [(LEG_TRACKS, 4), (TORSO_TRACKS, 1), (SOUND_TRACKS, 4)]
)
def test_deletion_after_missed_updates(params: TrackParams, survives: int) -> None:
    bank = TrackBank(params)
    for k in range(20):
        bank.update(k * DT, [(5.0, 0.2)])
    t0 = 100.0  # far beyond any hold: plain misses
    for miss in range(1, survives + 1):
        (t,) = bank.update(t0 + miss * DT, [])
        assert t.missed_updates == miss
    assert bank.update(t0 + (survives + 1) * DT, []) == []


def test_gate_decides_association_or_a_new_track() -> None:
    bank = TrackBank(LEG_TRACKS)
    bank.update(0.0, [(3.0, 0.0)])
    (t,) = bank.update(0.2, [(3.5, 0.0)])  # 0.5 m away: same track, moved
    assert t.id == 0 and 3.0 < t.range_m < 3.5
    tracks = bank.update(0.4, [(5.0, 0.0)])  # 1.6 m from the track: outside the 1 m gate
    assert sorted(tr.id for tr in tracks) == [0, 1]
    assert {tr.id: tr.missed_updates for tr in tracks} == {0: 1, 1: 0}


def test_nearest_measurement_is_taken() -> None:
    bank = TrackBank(LEG_TRACKS)
    bank.update(0.0, [(3.0, 0.0)])
    tracks = bank.update(0.2, [(3.0, 0.45), (3.0, 0.05)])  # 1.3 m and 0.15 m off
    by_id = {t.id: t for t in tracks}
    assert by_id[0].bearing_rad == pytest.approx(0.025, abs=0.01)
    assert by_id[1].bearing_rad == pytest.approx(0.45)
    # A spawn within the 1 m merge distance of a track is merged into it.
    bank = TrackBank(LEG_TRACKS)
    bank.update(0.0, [(3.0, 0.0)])
    (t,) = bank.update(0.2, [(3.0, 0.25), (3.0, 0.05)])
    assert t.id == 0 and 0.05 < t.bearing_rad < 0.25


def test_bearing_gate_is_absolute_and_wraps() -> None:
    bank = TrackBank(TORSO_TRACKS)
    bank.update(0.0, [(4.0, math.pi - 0.02)])
    (t,) = bank.update(0.2, [(4.0, -math.pi + 0.02)])  # 2.3° away across ±pi
    assert t.id == 0 and abs(abs(t.bearing_rad) - math.pi) < 0.05
    tracks = bank.update(0.4, [(4.0, math.pi - 0.5)])  # -28°: outside a 10° gate
    assert len(tracks) == 2  # the seed's signed, unwrapped test would have let it through


def test_merge_of_close_tracks() -> None:
    bank = TrackBank(LEG_TRACKS)
    assert len(bank.update(0.0, [(3.0, 0.2), (3.0, -0.2)])) == 2  # 1.19 m apart
    # Each track takes its own measurement; corrected, they end 0.91 m apart: merged.
    (t,) = bank.update(0.2, [(3.0, 0.12), (3.0, -0.12)])
    assert t.id == 0 and t.bearing_rad == pytest.approx(0.0, abs=1e-9)
    # The seed resets a merged track's variance to 1e-6 *before* the cycle's predict and
    # correct (it merges first), so the track leaves the cycle with (1e-6 + Q) R / (1e-6 + Q + R)
    q, r = 0.1, 0.1
    assert t.covariance[0, 0] == pytest.approx((1e-6 + q) * r / (1e-6 + q + r))
    qb = LEG_TRACKS.q_bearing_rad2
    assert t.covariance[1, 1] == pytest.approx((1e-6 + qb) * qb / (1e-6 + 2 * qb))
    fused = TrackBank(TrackParams(**{**LEG_TRACKS.__dict__, "merge_resets_variance": False}))
    fused.update(0.0, [(3.0, 0.2), (3.0, -0.2)])
    (t,) = fused.update(0.2, [(3.0, 0.12), (3.0, -0.12)])
    assert 0.0 < t.covariance[0, 0] < 0.05 and t.bearing_rad == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("params", [LEG_TRACKS, TORSO_TRACKS])
def test_a_merged_track_renders_as_wide_as_a_tracked_one(params: TrackParams) -> None:
    # Two people 12° apart at 5 m, each measured every cycle: the nearer measurement's track
    # and the spawn of the other merge (torso: under 10° after the correction; legs: under
    # 1 m). The merged track is a normal of the modality's width in the grid, not a one-cell
    # spike (the 1e-6 reset left as the rendered variance was one).
    from hwbridge.perception.grid import GridSpec, render_tracks

    spec = GridSpec()
    bank = TrackBank(params)
    single = TrackBank(params)
    zs = [(5.0, math.radians(4.0)), (5.0, math.radians(-4.0))]
    for k in range(5):
        tracks = bank.update(k * DT, zs)
        ref = single.update(k * DT, [zs[0]])
    assert len(tracks) == 1
    cells = int(np.count_nonzero(render_tracks(spec, tracks, "normal") > 0.5))
    ref_cells = int(np.count_nonzero(render_tracks(spec, ref, "normal") > 0.5))
    assert cells >= 2 and cells >= ref_cells // 2, (cells, ref_cells)
    assert tracks[0].bearing_std_rad > 0.5 * ref[0].bearing_std_rad


@pytest.mark.parametrize(
    ("params", "survives"), [(LEG_TRACKS, 4), (TORSO_TRACKS, 1), (SOUND_TRACKS, 4)]
)
def test_a_cycle_without_measurements_only_predicts(params: TrackParams, survives: int) -> None:
    # The paper: a track without a measurement is predicted only, its uncertainty grows and
    # it is removed past the threshold -- from the first empty cycle, however recent the
    # last detection (no re-injection hold by default).
    bank = TrackBank(params)
    for k in range(20):
        bank.update(k * DT, [(5.0, 0.2)])
    (t,) = bank.tracks
    var = t.covariance[0, 0]
    for miss in range(1, survives + 1):
        (t,) = bank.update((19 + miss) * DT, [])
        assert t.missed_updates == miss
        assert t.covariance[0, 0] == pytest.approx(var + miss * params.q_range_m2)
        assert (t.range_m, t.bearing_rad) == pytest.approx((5.0, 0.2))
    assert bank.update((20 + survives) * DT, []) == []


def test_a_phantom_dies_while_empty_and_busy_cycles_alternate() -> None:
    # One false detection at 6 m, while a real person 3 m away is detected every other
    # cycle (the laser sees nothing in the others). Predict-only deletes the phantom after
    # 4 misses; the person's track survives its gaps.
    bank = TrackBank(LEG_TRACKS)
    bank.update(0.0, [(3.0, 0.0), (6.0, 1.0)])
    alive = []
    for k in range(1, 40):
        z = [(3.0, 0.0)] if k % 2 == 0 else []
        alive.append([(round(t.range_m), round(t.bearing_rad)) for t in bank.update(k * DT, z)])
    assert (6, 1) in alive[3] and (6, 1) not in alive[4]  # 4 misses survived, the 5th not
    assert all(a == [(3, 0)] for a in alive[4:])
    # The seed code's hold corrects every track with its own mean in each empty cycle: the
    # phantom's variance stays bounded and it never goes.
    held = TrackBank(LEG_TRACKS_SEED_CODE)
    held.update(0.0, [(3.0, 0.0), (6.0, 1.0)])
    for k in range(1, 40):
        tracks = held.update(k * DT, [(3.0, 0.0)] if k % 2 == 0 else [])
    assert len(tracks) == 2


def test_seed_code_hold_reinjects_tracks_during_a_short_dropout() -> None:
    assert LEG_TRACKS_SEED_CODE.hold_s == 1.0 and TORSO_TRACKS_SEED_CODE.hold_s == 1.0
    bank = TrackBank(LEG_TRACKS_SEED_CODE)  # hold 1 s
    for k in range(10):
        bank.update(k * DT, [(3.0, 0.1)])
    last = 9 * DT
    for k in range(1, 5):  # 0.8 s without detections: held, not missed
        (t,) = bank.update(last + k * DT, [])
        assert t.missed_updates == 0 and t.covariance[0, 0] < 0.1
    survivors = [bank.update(last + k * DT, []) for k in range(5, 11)]
    assert survivors[-1] == []  # beyond the hold: 4 misses then deleted


def test_unmatched_tracks_are_deleted_but_others_keep_going() -> None:
    bank = TrackBank(LEG_TRACKS)
    bank.update(0.0, [(3.0, 0.5), (3.0, -0.5)])
    for k in range(1, 8):
        tracks = bank.update(k * DT, [(3.0, 0.5)])
    assert [round(t.bearing_rad, 3) for t in tracks] == [0.5]


def static_person_views(
    model: str, motion: list[Pose2D], person: tuple[float, float] = (4.0, 2.0)
) -> tuple[list[float], list[tuple[float, float]]]:
    """Track one detection of a static person, then predict only from odometry."""

    def seen(pose: Pose2D) -> tuple[float, float]:
        c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
        dx, dy = person[0] - pose.x_m, person[1] - pose.y_m
        x, y = c * dx + s * dy, -s * dx + c * dy
        return math.hypot(x, y), math.atan2(y, x)

    params = TrackParams(
        **{
            **LEG_TRACKS.__dict__,
            "motion_model": model,
            "delete_range_var_m2": 1e9,
            "delete_bearing_var_rad2": 1e9,
            "hold_s": 0.0,
        }
    )
    bank = TrackBank(params)
    bank.update(0.0, [seen(motion[0])], motion[0])
    errors, truth = [], []
    for k, pose in enumerate(motion[1:], start=1):
        (t,) = bank.update(100.0 + k * DT, [], pose)
        r, b = seen(pose)
        truth.append((r, b))
        errors.append(math.hypot(t.x_m - r * math.cos(b), t.y_m - r * math.sin(b)))
    return errors, truth


def test_static_person_while_the_robot_turns_in_place() -> None:
    poses = [Pose2D(0.0, 0.0, 0.1 * k) for k in range(20)]  # 0.5 rad/s at 5 Hz
    for model in ("exact", "seed"):
        errors, truth = static_person_views(model, poses)
        assert max(errors) < 1e-9, model  # pure rotation: both models are exact
    assert truth[-1][1] < 0.0  # the person moved to the robot's right as it turned left


def test_static_person_while_the_robot_drives_and_turns() -> None:
    poses = [Pose2D(0.0, 0.0, 0.0)]
    for _ in range(20):
        poses.append(poses[-1].compose(0.1, 0.0, 0.06))  # 0.5 m/s, 0.3 rad/s, 5 Hz
    exact, _ = static_person_views("exact", poses)
    seed, _ = static_person_views("seed", poses)
    assert max(exact) < 1e-9
    assert max(seed) > 0.2  # the polar shortcut drifts for a person off the robot's axis
    straight = [Pose2D(0.1 * k, 0.0, 0.0) for k in range(21)]  # 2 m straight ahead
    exact, truth = static_person_views("exact", straight, person=(0.0, 3.0))  # abeam
    seed, _ = static_person_views("seed", straight, person=(0.0, 3.0))
    assert max(exact) < 1e-9 and truth[-1][0] == pytest.approx(math.hypot(2.0, 3.0))
    assert max(seed) > 2.0  # it shrank the range by 2 m and kept the bearing at 90°


def test_bearing_only_update_uses_the_nominal_range() -> None:
    bank = TrackBank(SOUND_TRACKS)
    (t,) = bank.update_bearings(0.0, [0.4])
    assert t.range_m == SOUND_TRACKS.nominal_range_m and t.bearing_rad == pytest.approx(0.4)


def test_invalid_params() -> None:
    with pytest.raises(InvalidCommand):
        TrackParams(0.1, 0.1, "mahalanobis", 1.0, 1.0, 1.0, 1.0)  # type: ignore[arg-type]
    with pytest.raises(InvalidCommand):
        TrackParams(0.0, 0.1, "euclidean", 1.0, 1.0, 1.0, 1.0)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.lists(st.tuples(st.floats(0.2, 12.0), st.floats(-math.pi, math.pi)), max_size=5),
        min_size=1,
        max_size=25,
    ),
    st.sampled_from(
        [
            LEG_TRACKS,
            TORSO_TRACKS,
            SOUND_TRACKS,
            TrackParams(**{**LEG_TRACKS.__dict__, "keep_correlation": True}),
            TrackParams(**{**TORSO_TRACKS.__dict__, "merge_resets_variance": False}),
            TrackParams(**{**LEG_TRACKS.__dict__, "motion_model": "seed"}),
        ]
    ),
)
def test_bank_invariants_under_random_measurements(
    cycles: list[list[tuple[float, float]]], params: TrackParams
) -> None:
    bank = TrackBank(params)
    pose = Pose2D()
    for k, zs in enumerate(cycles):
        pose = pose.compose(0.05, 0.0, 0.03)
        tracks = bank.update(k * DT, zs, pose)
        ids = [t.id for t in tracks]
        assert len(ids) == len(set(ids))
        for t in tracks:
            assert -math.pi <= t.bearing_rad < math.pi and t.range_m >= 0.0
            assert t.covariance[0, 0] < params.delete_range_var_m2
            assert t.covariance[1, 1] < params.delete_bearing_var_rad2
            assert np.all(np.linalg.eigvalsh(t.covariance) > 0.0)
        for i, a in enumerate(tracks):  # no two tracks left within the merge distance
            for b in tracks[i + 1 :]:
                assert (
                    bank.distance(
                        np.array([a.range_m, a.bearing_rad]), np.array([b.range_m, b.bearing_rad])
                    )
                    >= params.merge_distance
                )


@pytest.mark.parametrize("bad", [(math.nan, 0.0), (3.0, math.inf), (-1.0, 0.0)])
def test_bad_measurement_is_refused_and_the_bank_unchanged(bad: tuple[float, float]) -> None:
    bank = TrackBank(LEG_TRACKS)
    bank.update(0.0, [(3.0, 0.0)])
    with pytest.raises(InvalidCommand):
        bank.update(0.2, [(3.0, 0.0), bad])
    (t,) = bank.tracks
    assert t.age_updates == 1 and t.range_m == pytest.approx(3.0)


def test_odometry_samples_and_poses_are_interchangeable() -> None:
    from hwbridge.types import Odometry, Twist

    a, b = TrackBank(LEG_TRACKS), TrackBank(LEG_TRACKS)
    poses = [Pose2D(0.0, 0.0, 0.0), Pose2D(0.3, 0.1, 0.2)]
    for k, pose in enumerate(poses):
        ta = a.update(0.2 * k, [(3.0, 0.4)] if k == 0 else [], pose)
        tb = b.update(0.2 * k, [(3.0, 0.4)] if k == 0 else [], Odometry(0.2 * k, pose, Twist()))
    assert (ta[0].range_m, ta[0].bearing_rad) == (tb[0].range_m, tb[0].bearing_rad)
