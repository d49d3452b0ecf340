"""p1_demo: short runs in both perception modes, lock-step reproducibility, the paper's
script, the shipped perception model."""

from __future__ import annotations

import math

import numpy as np

from hwbridge.experiments.scenario import get_scenario
from hwbridge.experiments.scenarios.p1_demo import ZONES, task_plan
from hwbridge.perception.p1_modelled import P1PerceptionModel

#: A participant standing 2-2.5 m away: the Create's camera sees a standing face there.
NEAR = {"dist_min_m": 2.0, "dist_max_m": 2.5}


def test_the_script_commands_each_robot_once_two_to_one_zone_then_free_tasks() -> None:
    for seed in range(20):
        plan = task_plan(np.random.default_rng(seed), 11)
        assert len(plan) == 11
        first3 = plan[:3]
        assert sorted(r for r, _ in first3) == [0, 1, 2]
        zones = sorted(z for _, z in first3)
        assert zones in (["green", "red", "red"], ["green", "green", "red"])
        assert all(r in (0, 1, 2) and z in ZONES for r, z in plan[3:])


def test_modelled_tasks_succeed_and_a_seed_reproduces_the_result_exactly() -> None:
    sc = get_scenario("p1_demo")
    params = {**NEAR, "tasks_per_participant": 2}
    first = sc.execute(sc.context(0, 5, params=params))
    assert first.status != "error", first.error
    assert "[modelled]" in first.detail
    assert first.success, first.detail
    assert first.metrics["right_robot_selected"] == 1.0
    assert first.metrics["right_zone_reached"] == 1.0
    assert first.metrics["wrong_executions"] == 0.0
    assert 0.0 < first.metrics["time_to_select_s"] < first.metrics["time_to_command_s"]
    # the selection timeline and each robot's world-frame track are in the result
    assert "selection" in first.traces and "create1/world" in first.traces
    sel = first.traces["selection"]
    assert set(np.unique(sel.column("selected_robot"))) <= {0.0, 1.0, 2.0, 3.0}
    assert 1.0 in set(sel.column("selected_robot")) | set(sel.column("target_robot"))
    # the second task replays the first as its lead-in (a command is taken there); the
    # first seconds of it, run twice, are identical (lock-step, seeded)
    short = {**params, "timeout_s": 8.0}
    a = sc.execute(sc.context(1, 5, params=short))
    b = sc.execute(sc.context(1, 5, params=short))
    assert a.status != "error", a.error
    assert a.metrics["lead_in_commands"] >= 1.0
    assert a == b


def test_a_user_too_close_for_the_camera_is_never_selected() -> None:
    """At 0.7 m the Create's 30-degree-up camera does not see a standing user's face (the
    face of the shortest, 1.55 m, user leaves the frame's top nearer than ~1.0 m; at the
    earlier 20 degrees this held at 1 m): nobody is selected, the task fails by timeout, as
    in the rendered mode."""
    sc = get_scenario("p1_demo")
    params = {
        "dist_min_m": 0.7,
        "dist_max_m": 0.7,
        "tasks_per_participant": 1,
        "task_timeout_s": 8.0,
        "timeout_s": 10.0,
    }
    r = sc.execute(sc.context(0, 2, params=params))
    assert r.status == "failure", r.detail
    assert r.metrics["right_robot_selected"] == 0.0
    assert r.metrics["ties"] >= 1.0


def test_a_user_3_5_to_4_m_away_is_selected_and_commands_the_robot() -> None:
    """Faces under the cascade's 24 px window are scored by the small-face pass, and the
    shipped model says so: the far user's task succeeds (it never did before)."""
    sc = get_scenario("p1_demo")
    params = {"dist_min_m": 3.5, "dist_max_m": 4.0, "tasks_per_participant": 1}
    r = sc.execute(sc.context(0, 3, params=params))
    assert r.status != "error", r.error
    assert r.metrics["distance_m"] >= 3.5
    assert r.success, r.detail
    assert r.metrics["right_robot_selected"] == 1.0


def test_rendered_mode_selects_the_robot_the_user_looks_at() -> None:
    """Haar + optical flow on each robot's rendered 640x480 frames (a few seconds only)."""
    sc = get_scenario("p1_demo")
    params = {**NEAR, "perception": "rendered", "tasks_per_participant": 1, "timeout_s": 2.0}
    r = sc.execute(sc.context(0, 1, params=params))
    assert r.status != "error", r.error
    assert "[rendered]" in r.detail
    assert "[tiny]" in r.detail  # the default renderer
    assert r.metrics["right_robot_selected"] == 1.0, r.detail
    assert math.isfinite(r.metrics["time_to_select_s"])


def test_the_shipped_model_says_the_face_score_falls_with_head_yaw_and_distance() -> None:
    m = P1PerceptionModel.load()
    assert m.provenance and m.provenance["command"] == "hwbridge calibrate p1-perception"
    assert m.provenance["face_params"]["small_face_upscale"] == 2.0
    for d in (2.0, 3.5, 4.0):  # 3.5 and 4 m: faces under 24 px, the small-face pass
        front, _, p_front = m.face.stats(d, 0.0)
        assert p_front >= 0.75 and front > 5.0, d
        assert front > m.face.stats(d, math.radians(15))[0] > m.face.stats(d, math.radians(45))[0]
    assert m.face.stats(3.0, 0.0)[0] > m.face.stats(4.5, 0.0)[0]
    # the grid holds faces in view; whether a face is in view (not at 1 m for the tilted
    # Create camera) is the model's vertical field-of-view test
    assert m.vfov_rad is not None and 0.5 < m.vfov_rad < m.hfov_rad
    assert min(m.gesture.p_correct) >= 0.0 and max(m.gesture.p_correct) <= 1.0


def test_marker_localisation_stays_on_the_truth_where_dead_reckoning_drifts() -> None:
    """A worn Create (its odometry over-counts turns by 4 %) sent to a zone: on the marker
    localiser (modelled observations) it knows where it is when it enters the zone; on dead
    reckoning the same robot is 0.2 m off its belief there."""
    sc = get_scenario("p1_demo")
    params = {**NEAR, "tasks_per_participant": 1, "track_scale": 1.04}
    fused = sc.execute(sc.context(0, 7, params={**params, "localisation": "markers"}))
    dead = sc.execute(sc.context(0, 7, params={**params, "localisation": "odometry"}))
    for r in (fused, dead):
        assert r.status != "error", r.error
        assert r.metrics["right_zone_reached"] == 1.0, r.detail
    assert "[markers]" in fused.detail and "[odometry]" in dead.detail
    assert fused.metrics["marker_fixes"] >= 20
    assert dead.metrics["marker_fixes"] == 0.0
    assert fused.metrics["arrival_error_m"] < 0.06
    assert dead.metrics["arrival_error_m"] > 0.12
    assert fused.metrics["arrival_error_max_m"] < 0.08


def test_an_impatient_user_lowers_the_arm_after_turning_to_the_next_robot() -> None:
    """The impatient participant turns to the next robot as soon as the commanded one drives
    off, its arm still up; the arm still comes down ``arm_down_s`` after the command (here
    at most 0.3 s), before the next robot can glow and be waved at (the reaction alone is
    >= 0.3 s). It used to stay up, waving the old command at the next robot."""
    sc = get_scenario("p1_demo")
    params = {**NEAR, "tasks_per_participant": 2, "impatient_p": 1.0, "arm_down_max_s": 0.3}
    r = sc.execute(sc.context(1, 5, params={**params, "timeout_s": 20.0}))
    assert r.status != "error", r.error
    assert r.metrics["lead_in_commands"] >= 1.0
    sel = r.traces["selection"]
    t = np.asarray(sel.column("t_s"))
    cmd = np.asarray(sel.column("last_command_robot"))
    wave = np.asarray(sel.column("wave_side"))
    first_cmd = int(np.argmax(cmd > 0))  # the lead-in's command was seen at this tick
    assert cmd[first_cmd] > 0
    after = (t > t[first_cmd]) & (t <= t[first_cmd] + 0.3 + 0.2)
    assert after.any()
    assert (wave[after] == 0.0).any(), list(zip(t[after], wave[after], strict=True))
