"""Short runs of paper 2's four scenarios (rendered perception, 1 trial each, reduced
durations), their report figures, seeding and the perception option."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import pytest

from hwbridge.errors import ConfigError
from hwbridge.experiments import get_scenario, run_trials
from hwbridge.experiments.scenario import Sweep

pytest.importorskip("pybullet")


def sweep(name: str, **params: object) -> Sweep:
    return run_trials(name, 1, seed=3, params=params, workers=0, progress=False)  # type: ignore[arg-type]


def check(s: Sweep, tmp_path: Path, figure: str) -> None:
    t = s.trials[0]
    assert t.status in ("success", "failure"), t.error
    assert t.detail
    assert t.params["perception"] == "rendered"
    scn = get_scenario(s.scenario)
    md = scn.report_extras(s, tmp_path)
    assert "Perception mode: **rendered**" in md
    assert (tmp_path / figure).stat().st_size > 0


def test_exp_a_layout_puts_the_interactor_at_each_inner_position_six_times() -> None:
    from hwbridge.experiments.scenarios.p2_exp_a import OUTER_SUBSETS, SCENARIO, layout

    seen = [0, 0, 0, 0]
    for i in range(24):
        subs = layout(SCENARIO.context(i, 5))
        assert sorted(subs) == sorted(("LTS", "LT", "TS", "T", *OUTER_SUBSETS))
        assert all("T" in s for s in subs[:4]) and not any("T" in s for s in subs[4:])
        seen[subs.index("LTS")] += 1
    assert seen == [6, 6, 6, 6]


def test_exp_a_short_run_with_the_shipped_defaults(tmp_path: Path) -> None:
    s = sweep("p2_exp_a", timeout_s=2.0)
    check(s, tmp_path, "p2_exp_a.png")
    t = s.trials[0]
    assert t.metrics["cycles"] >= 9  # 5 Hz grid cycles over 2 s
    att = t.traces["p2/attention"]
    assert len(att) == t.metrics["cycles"]


def test_exp_a_is_repeatable_from_its_seed() -> None:
    a = sweep("p2_exp_a", timeout_s=1.0, torso_rate_hz=2.0)
    b = sweep("p2_exp_a", timeout_s=1.0, torso_rate_hz=2.0)
    assert a.trials[0].metrics == b.trials[0].metrics
    assert a.trials[0].detail == b.trials[0].detail
    assert a.trials[0].traces["p2/attention"] == b.trials[0].traces["p2/attention"]


def test_exp_b_approaches_the_caller_and_stops_near_2m(tmp_path: Path) -> None:
    s = sweep("p2_exp_b", timeout_s=14.0, range_m=4.5, separations_m="2.5", torso_rate_hz=2.0)
    check(s, tmp_path, "p2_exp_b_fig6.png")
    m = s.trials[0].metrics
    assert m["separation_m"] == 2.5
    assert m["arrived"] == 1.0, s.trials[0].detail
    assert abs(m["stop_range_m"] - 2.0) < 0.4
    assert m["approach_time_s"] < 14.0


def test_exp_c_short_run(tmp_path: Path) -> None:
    s = sweep("p2_exp_c", timeout_s=5.0, people=3, torso_rate_hz=2.0)
    check(s, tmp_path, "p2_exp_c_timeline_0.png")
    t = s.trials[0]
    roles = t.traces["p2/roles"]
    assert len(roles) >= 2 and set(roles.column("interactor")) <= {0.0, 1.0, 2.0}
    assert len(t.traces["p2/cycles"]) >= 20


def test_exp_d_short_run(tmp_path: Path) -> None:
    s = sweep("p2_exp_d", timeout_s=5.0, torso_rate_hz=2.0)
    check(s, tmp_path, "p2_exp_d.png")
    t = s.trials[0]
    assert "user 0 (" in t.detail
    assert math.isfinite(t.metrics["start_m"])


def test_exp_d_population_is_seeded_and_has_the_habits() -> None:
    from hwbridge.experiments.scenarios.p2_exp_d import SCENARIO, population

    ctx = SCENARIO.context(0, 1)
    pop = population(ctx)
    assert len(pop) == 34
    assert pop == population(SCENARIO.context(7, 99))  # the population does not depend on the trial
    habits = {u.habit for u in population(SCENARIO.context(0, 1, params={"p_rare_clapper": 0.5}))}
    assert habits >= {"calls", "rare_clapper"}


def test_unknown_perception_is_a_clear_error() -> None:
    scn = get_scenario("p2_exp_a")
    with pytest.raises(ConfigError, match="perception must be one of"):
        scn.context(0, 0, params={"perception": "magic"})


def test_cli_perception_option(tmp_path: Path) -> None:
    import argparse
    import io

    from hwbridge.experiments.cli import register, run_experiment_command

    top = argparse.ArgumentParser().add_subparsers()
    register(top)
    p = top.choices["experiment"]
    args = p.parse_args(["square_odometry", "--perception", "rendered", "--out", str(tmp_path)])
    err = io.StringIO()
    assert run_experiment_command(args, io.StringIO(), err) == 2
    assert "no perception option" in err.getvalue()


class GroundTruthCues:
    """A stand-in modelled source: every person's legs and (in view) torso, and the direction
    of whoever is sounding, from the sim's ground truth."""

    mode = "modelled"

    def __init__(self, scene: object) -> None:
        self.scene = scene

    def observe(self, robot: object, now_s: float) -> object:
        from hwbridge.perception.cues import Cues
        from hwbridge.perception.legs import LegDetection
        from hwbridge.perception.sound import SoundBearing
        from hwbridge.perception.torso import BoundingBox, TorsoDetection

        sc: Any = self.scene
        g = sc.truth()
        legs, torsos, sounds = [], [], []
        for name, person in sc.people.items():
            x, y, _ = person.pose()
            dx, dy = x - g.x_m, y - g.y_m
            c, s = math.cos(g.theta_rad), math.sin(g.theta_rad)
            rx, ry = c * dx + s * dy, -s * dx + c * dy
            r, b = math.hypot(rx, ry), math.atan2(ry, rx)
            legs.append(LegDetection(r, b, rx, ry, "person", "merged_pair", 0.3))
            if abs(b) < math.radians(31):
                torsos.append(TorsoDetection(BoundingBox(0, 0, 1, 1), 1.0, r, b))
            if sc.callers[name].active(now_s):
                sounds.append(SoundBearing(b, 40.0, now_s))
        return Cues(now_s, tuple(legs), tuple(torsos), tuple(sounds[:1]))


def test_a_modelled_cue_module_plugs_in_through_p2_cue_source(monkeypatch: Any) -> None:
    import types

    mod = types.ModuleType("hwbridge.perception.cues_modelled")
    mod.p2_cue_source = lambda ctx, scene: GroundTruthCues(scene)  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "hwbridge.perception.cues_modelled", mod)
    s = sweep("p2_exp_b", perception="modelled", timeout_s=20.0, separations_m="3.0")
    t = s.trials[0]
    assert t.params["perception"] == "modelled"
    assert t.success, t.detail
    assert abs(t.metrics["stop_range_m"] - 2.0) < 0.3


def test_only_the_person_the_robot_faces_answers_its_happy_sound() -> None:
    from types import SimpleNamespace

    from hwbridge.experiments.scenarios.p2_common import Caller, CallPattern, GameMaster
    from hwbridge.types import Pose2D

    class At:
        def __init__(self, x: float, y: float) -> None:
            self.xy = (x, y)

        def pose(self) -> tuple[float, float, float]:
            return (*self.xy, 0.0)

    robot = [Pose2D(0.0, 0.0, 0.0)]
    # the interactor 2 m ahead-left, a bystander 2 m ahead-right: both within 3.5 m
    people = {"I": At(2.0, 1.2), "B": At(2.0, -0.3)}
    callers = {"I": Caller("I", CallPattern()), "B": Caller("B", None)}
    songs: list[Any] = []
    scene: Any = SimpleNamespace(
        people=people,
        callers=callers,
        truth=lambda: robot[0],
        speaker=SimpleNamespace(events=songs),
    )
    who: list[str | None] = []
    gm = GameMaster(scene, on_arrival=lambda t, w: who.append(w))
    assert gm.faced(Pose2D(0.0, 0.0, 0.0)) == "B"  # 8.5° off the heading, the interactor 31°
    assert gm.faced(Pose2D(0.0, 0.0, math.radians(31.0))) == "I"
    assert gm.faced(Pose2D(0.0, 0.0, math.pi)) is None  # nobody in front

    def song(t: float) -> Any:
        return SimpleNamespace(requested=SimpleNamespace(name="happy"), start_s=t)

    songs.append(song(1.0))  # the robot stops facing the bystander: the interactor ignores it
    gm._hook(1.0)
    assert who == [None] and not callers["I"].answers
    robot[0] = Pose2D(0.0, 0.0, math.radians(31.0))
    songs.append(song(2.0))  # now facing the interactor: she answers after the delay
    gm._hook(2.0)
    assert who == [None, "I"]
    ((a, b),) = callers["I"].answers
    assert a == pytest.approx(2.0 + gm.answer_delay_s) and b - a == pytest.approx(gm.answer_s)


def test_exp_b_short_run_in_modelled_perception() -> None:
    # the modelled cue source on the scenario's own sim Husky (its body is excluded from the
    # line-of-sight rays); the robot approaches the caller 4.5 m ahead and stops near 2 m
    s = run_trials(
        "p2_exp_b",
        1,
        seed=3,
        params={
            "perception": "modelled",
            "timeout_s": 16.0,
            "range_m": 4.5,
            "separations_m": "2.5",
        },
        workers=0,
        progress=False,
    )
    t = s.trials[0]
    assert t.status in ("success", "failure"), t.error
    assert t.params["perception"] == "modelled"
    assert t.metrics["arrived"] == 1.0, t.detail
    assert abs(t.metrics["stop_range_m"] - 2.0) < 0.4
    assert t.metrics["stop_bearing_deg"] < t.metrics["stop_midpoint_bearing_deg"], t.detail


def test_exp_d_chatting_pair_stands_in_profile_inside_the_room() -> None:
    from contextlib import ExitStack

    from hwbridge.experiments.scenarios.p2_exp_d import SCENARIO, population

    pop = population(SCENARIO.context(0, 0))
    # the users nearest each side wall, and two near the middle
    order = sorted(range(len(pop)), key=lambda k: pop[k].lateral_m)
    for k in (order[0], order[-1], order[len(order) // 2], order[len(order) // 2 + 1]):
        ctx = SCENARIO.context(k, 0, params={"perception": "modelled"})
        with ExitStack() as stack:
            setup = SCENARIO.build(ctx, stack)
            people = {n: p.pose() for n, p in setup.extra["scene"].people.items()}
        robot = (0.8, 0.0)
        for a, b in (("B2", "B3"), ("B3", "B2")):
            x, y, yaw = people[a]
            # faces the partner, and the robot sees the body side-on (70-110 deg)
            assert math.atan2(people[b][1] - y, people[b][0] - x) == pytest.approx(yaw)
            to_robot = math.atan2(robot[1] - y, robot[0] - x)
            rel = abs(math.degrees(math.remainder(yaw - to_robot, math.tau)))
            assert 70.0 <= rel <= 110.0, (k, a, rel)
        for n, (x, y, _) in people.items():
            assert 0.0 < x < 8.0 and abs(y) <= 2.5 - 0.4 + 1e-9, (k, n, x, y)
        names = list(people)
        for i, a in enumerate(names):
            for b in names[i + 1 :]:
                d = math.hypot(people[a][0] - people[b][0], people[a][1] - people[b][1])
                assert d >= 0.8, (k, a, b, d)


def test_exp_d_chatting_pair_distance_is_a_parameter() -> None:
    """``chat_gap_min_m`` / ``chat_gap_max_m`` place the pair's midpoint across the room from
    the user; the defaults (1.3-1.8 m) are the layout the figures were measured on, and a
    wider gap moves the pair out (on the side with room for it)."""
    from contextlib import ExitStack

    from hwbridge.experiments.scenarios.p2_exp_d import SCENARIO, population

    pop = population(SCENARIO.context(0, 0))
    k = max(range(len(pop)), key=lambda i: abs(pop[i].lateral_m))  # room on the far side

    def lateral_gap(**params: object) -> float:
        ctx = SCENARIO.context(k, 0, params={"perception": "modelled", **params})
        with ExitStack() as stack:
            people = {
                n: p.pose() for n, p in SCENARIO.build(ctx, stack).extra["scene"].people.items()
            }
        mid_y = 0.5 * (people["B2"][1] + people["B3"][1])
        return abs(mid_y - people["U"][1])

    assert SCENARIO.params["chat_gap_min_m"] == 1.3 and SCENARIO.params["chat_gap_max_m"] == 1.8
    assert 1.3 - 1e-9 <= lateral_gap() <= 1.8 + 1e-9
    assert lateral_gap(chat_gap_min_m=2.4, chat_gap_max_m=2.4) == pytest.approx(2.4, abs=1e-9)
    with pytest.raises(ConfigError):
        lateral_gap(chat_gap_min_m=2.0, chat_gap_max_m=1.0)
