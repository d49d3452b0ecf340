"""Paper 2, Experiment D: 34 non-expert users call the robot across an 8 x 5 m room.

Pourmehr et al., section IV-D and Fig. 7: each of 34 participants called the robot over from
across an 8 x 5 m room without leaving their spot; three research assistants stood at the far
end with them: one facing the robot (silent), two facing each other and chatting. The robot
picked the participant in 85 % of trials. The five failures were all about sound: two
participants clapped too rarely to be detected (the robot went to the chatting pair), two
stopped calling once the robot moved (distracted by the chat again), and one approach to the
silent bystander, possibly an echo of the participant.

Here: a room of ``room_x_m`` x ``room_y_m`` (walls with collision: the laser and camera see
them); the robot starts 0.8 m from one short wall facing down the room. A seeded population
of ``population`` users (``population_seed``; trial ``i`` is user ``i mod population``)
draws for each user:

* height U(1.50, 1.95) m; voice level N(``voice_db_spl``, 4 dB) clipped to 55-75 dB SPL at
  1 m (default mean 70 dB: calling across a room is a raised-to-loud voice; ANSI S3.5-1997
  gives 62.4 dB for normal, 68.3 raised and 74.3 loud vocal effort at 1 m);
* start distance U(``min_start_m``, ``max_start_m``) from the robot, across the room's width
  within ±1.2 m of its centre line;
* a calling habit: ``"calls"`` (a call of 0.8-1.5 s every 2-5 s), ``"rare_clapper"`` (a
  0.15 s clap every 10-15 s, probability ``p_rare_clapper``), ``"stops_when_moving"`` (calls,
  but stops once the robot has moved 0.5 m; ``p_stops_when_moving``).

Bystanders: one stands 1.0-1.5 m beside the user facing the robot, silent; two stand
together at the other side, their midpoint U(``chat_gap_min_m``, ``chat_gap_max_m``) =
U(1.3, 1.8) m across the room from the user (swapped with the silent one when the pair would
not fit inside the walls, clipped to them when neither side fits), 0.9 m apart and facing
each other across the robot's line of sight, so both are in profile to the robot (the paper
contrasts them with the people "facing the robot"), talking in turn at normal vocal effort
(``chat_db_spl`` 62 dB), each for ``chat_turn_s`` (2.2 s) of every 6 s. The paper gives no
distances between the four people; with the default gap the nearer chatter stands 0.85-1.35 m
from the user, inside the 1.5 m below which the paper's Exp B could not tell two people apart
at 7 m. Everyone
answers nothing except the user, who answers the robot's happy sound when it stops within
3.5 m of them.

Success, from ground truth: the robot's first stop (happy sound) within ``timeout_s`` is at
the user — the user is the person the robot attended, at most ``max_stop_range_m`` (3 m)
away and within ``max_bearing_deg`` of its heading. The paper scores whether the robot
"distinguished the participant as the interested person", not how far from them it stopped;
a stop short of 2 m (aimed at a point behind the user) still picked the user (the stop
range is the metric ``stop_range_m``). A failure's detail names whom the robot went to
(silent bystander / chatting bystander / nobody), the winning cell's cue values and the user's
habit. Reference: the paper's 29/34 (85 %).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hwbridge.errors import ConfigError
from hwbridge.experiments.scenario import ParamValue, Score, Setup, Sweep, Trace, TrialContext
from hwbridge.experiments.scenarios import p2_common as pc
from hwbridge.experiments.stats import Reference
from hwbridge.runner import RunResult
from hwbridge.types import Pose2D

__all__ = ["SCENARIO", "ExpD", "User", "population"]

HABITS = ("calls", "rare_clapper", "stops_when_moving")
ROLES = {
    "U": "user",
    "B1": "silent bystander",
    "B2": "chatting bystander",
    "B3": "chatting bystander",
}


@dataclass(frozen=True)
class User:
    """One participant of the population."""

    index: int
    height_m: float
    voice_db_spl: float
    start_m: float
    lateral_m: float
    habit: str
    period_s: float
    burst_s: float
    bystander_left: bool


def population(ctx: TrialContext) -> list[User]:
    """The seeded population (the same for every trial of a sweep with these parameters)."""
    n = ctx.int_param("population")
    rng = np.random.default_rng(ctx.int_param("population_seed"))
    p_clap, p_stop = ctx.float_param("p_rare_clapper"), ctx.float_param("p_stops_when_moving")
    probs = np.array([1.0 - p_clap - p_stop, p_clap, p_stop])
    if not (np.all(probs >= 0) and abs(probs.sum() - 1.0) < 1e-9):
        raise ConfigError("need p_rare_clapper + p_stops_when_moving <= 1")
    out = []
    for k in range(n):
        habit = str(rng.choice(HABITS, p=probs))
        if habit == "rare_clapper":
            period, burst = float(rng.uniform(10.0, 15.0)), 0.15
        else:
            period, burst = float(rng.uniform(2.0, 5.0)), float(rng.uniform(0.8, 1.5))
        out.append(
            User(
                k,
                round(float(rng.uniform(1.50, 1.95)), 3),
                float(np.clip(rng.normal(ctx.float_param("voice_db_spl"), 4.0), 55.0, 75.0)),
                float(rng.uniform(ctx.float_param("min_start_m"), ctx.float_param("max_start_m"))),
                float(rng.uniform(-1.2, 1.2)),
                habit,
                period,
                burst,
                bool(rng.random() < 0.5),
            )
        )
    return out


class ExpD(pc.FindCallerScenario):
    """See the module docstring."""

    name = "p2_exp_d"
    description = (
        "paper 2 Exp D: a seeded population of 34 users calls the robot across an 8x5 m room "
        "with a silent bystander facing it and two chatting; the first stop must be at the user"
    )
    params: Mapping[str, ParamValue] = {
        **pc.COMMON_PARAMS,
        "timeout_s": 60.0,
        "population": 34,
        "population_seed": 34,
        "room_x_m": 8.0,
        "room_y_m": 5.0,
        "min_start_m": 4.5,
        "max_start_m": 6.5,
        "p_rare_clapper": 2.0 / 34.0,
        "p_stops_when_moving": 2.0 / 34.0,
        "voice_db_spl": 70.0,
        "clap_db_spl": 75.0,
        "chat_db_spl": 62.0,
        "chat_turn_s": 2.2,
        "chat_gap_min_m": 1.3,
        "chat_gap_max_m": 1.8,
        "max_stop_range_m": 3.0,
        "max_bearing_deg": 15.0,
    }
    reference = Reference.paper(29, 34, "Pourmehr et al., paper 2, Exp D (section IV-D): 85 %")
    default_trials = 34

    def build(self, ctx: TrialContext, stack: ExitStack) -> Setup:
        from hwbridge.sim.person import Appearance, Person
        from hwbridge.sim.scene import build_room

        world = self.world(ctx, stack)
        lx, ly = ctx.float_param("room_x_m"), ctx.float_param("room_y_m")
        build_room(world, lx, ly, center_xy=(lx / 2, 0.0))
        start = Pose2D(0.8, 0.0, 0.0)
        scene = self.open_scene(ctx, stack, world, pose=start)
        pop = population(ctx)
        u = pop[ctx.index % len(pop)]
        rng = ctx.rng()
        robot_xy = (start.x_m, start.y_m)
        ux = min(start.x_m + math.sqrt(max(u.start_m**2 - u.lateral_m**2, 1.0)), lx - 0.5)
        uy = u.lateral_m
        side = 1.0 if u.bystander_left else -1.0
        b1_dx, b1_dy = float(rng.uniform(-0.3, 0.3)), float(rng.uniform(1.0, 1.5))
        gap_lo, gap_hi = ctx.float_param("chat_gap_min_m"), ctx.float_param("chat_gap_max_m")
        if not 0.0 < gap_lo <= gap_hi:
            raise ConfigError("need 0 < chat_gap_min_m <= chat_gap_max_m")
        c_dx, c_gap = float(rng.uniform(-0.5, 0.5)), float(rng.uniform(gap_lo, gap_hi))
        half_pair, wall = 0.45, ly / 2 - 0.4
        if abs(uy - side * c_gap) + half_pair > wall:  # no room for the pair on that side
            side = -side
        b1 = (min(ux + b1_dx, lx - 0.5), float(np.clip(uy + side * b1_dy, -wall, wall)))
        # the chatters face each other across the robot's line of sight (both in profile to
        # it; the paper contrasts them with the people "facing the robot")
        cx = min(lx - 0.9, ux + c_dx)
        cy = float(np.clip(uy - side * c_gap, -wall + half_pair, wall - half_pair))
        ang = math.atan2(cy - robot_xy[1], cx - robot_xy[0])
        px, py = -half_pair * math.sin(ang), half_pair * math.cos(ang)
        b2, b3 = (cx - px, cy - py), (cx + px, cy + py)
        spots = {
            "U": ((ux, uy), pc.face((ux, uy), robot_xy)),
            "B1": (b1, pc.face(b1, robot_xy)),
            "B2": (b2, pc.face(b2, b3)),
            "B3": (b3, pc.face(b3, b2)),
        }
        for name, ((x, y), yaw) in spots.items():
            app = Appearance(height_m=u.height_m) if name == "U" else None
            scene.people[name] = Person(world, x, y, yaw, appearance=app, name=name)
        if u.habit == "rare_clapper":
            pattern = pc.CallPattern(u.period_s, u.burst_s, float(rng.uniform(0, 3)), "clap")
            level = ctx.float_param("clap_db_spl")
        else:
            pattern = pc.CallPattern(u.period_s, u.burst_s, float(rng.uniform(0, 1)))
            level = u.voice_db_spl
        stop_m = 0.5 if u.habit == "stops_when_moving" else None
        scene.callers["U"] = pc.Caller("U", pattern, stop_when_robot_moved_m=stop_m).attach(
            scene.people["U"], level
        )
        scene.callers["B1"] = pc.Caller("B1", None)
        chat = ctx.float_param("chat_db_spl")
        phase = float(rng.uniform(0, 6))
        for name, off in (("B2", 0.0), ("B3", 3.0)):
            # the chatters talk to each other: they never answer the robot
            turn = pc.CallPattern(6.0, ctx.float_param("chat_turn_s"), phase + off)
            c = pc.Caller(name, turn, answers_robot=False)
            scene.callers[name] = c.attach(scene.people[name], chat)
        pc.GameMaster(scene).install()
        world.run_for(0.25)
        return self.setup(scene, user=u)

    def score(
        self, setup: Setup, ctx: TrialContext, run: RunResult, traces: Mapping[str, Trace]
    ) -> Score:
        _, log, arrivals = self.outcome(setup)
        u: User = setup.extra["user"]
        scene: pc.P2Scene = setup.extra["scene"]
        out = self.run_traces(setup)
        metrics = {
            "user": float(u.index),
            "habit": float(HABITS.index(u.habit)),
            "start_m": u.start_m,
            "voice_db_spl": u.voice_db_spl,
            "approach_time_s": math.nan,
            "stop_range_m": math.nan,
            "stop_bearing_deg": math.nan,
            "went_to": -1.0,
        }
        habit = f"user {u.index} ({u.habit})"
        if not arrivals:
            return Score(
                False, metrics, f"{habit}: no stop within {ctx.float_param('timeout_s')} s", out
            )
        ev = arrivals[0]
        who, why = pc.attended_at(log, scene, ev)
        rng_u, brg_u = pc.stop_geometry(log, ev.t_s, "U")
        metrics.update(
            approach_time_s=ev.t_s - run.start_s,
            stop_range_m=rng_u,
            stop_bearing_deg=math.degrees(brg_u),
            went_to=float(list(ROLES).index(who)) if who is not None else -1.0,
        )
        max_range = ctx.float_param("max_stop_range_m")
        ok = (
            who == "U"
            and rng_u <= max_range
            and math.degrees(brg_u) <= ctx.float_param("max_bearing_deg")
        )
        where = f"{rng_u:.2f} m, {math.degrees(brg_u):.1f}°"
        if ok:
            detail = f"{habit}: stopped at the user, {where}"
        elif who == "U":
            detail = f"{habit}: went to the user but stopped at {where} (too far or off-axis)"
        else:
            detail = f"{habit}: went to the {ROLES.get(who or '', 'no person')}; {why}"
        return Score(ok, metrics, detail, out)

    def report_extras(self, sweep: Sweep, folder: Path) -> str:
        done = [t for t in sweep.trials if t.status != "error" and "habit" in t.metrics]
        by_habit = []
        for h, name in enumerate(HABITS):
            ts = [t for t in done if int(t.metrics["habit"]) == h]
            by_habit.append((name, sum(t.success for t in ts), len(ts)))
        went: dict[str, int] = {}
        for t in done:
            if t.success:
                continue
            code = int(t.metrics.get("went_to", -1))
            key = "no stop / no person" if code < 0 else ROLES[list(ROLES)[code]]
            if code == 0:
                key = "user (stop too far or off-axis)"
            went[key] = went.get(key, 0) + 1
        png = folder / "p2_exp_d.png"
        _plot(by_habit, went, sweep, png)
        lines = [
            "## Paper 2, Exp D",
            "",
            f"Perception mode: **{sweep.params.get('perception')}**. Paper: 85 % (29/34); its "
            "failures: 2 rare clappers and 2 who stopped calling (went to the chatting pair), 1 "
            "approach to the silent bystander.",
            "",
            "| habit | successes | rate | Wilson 95 % |",
            "|---|---|---|---|",
            *pc.wilson_rows(by_habit),
            "",
            "| failure: the robot went to | trials |",
            "|---|---|",
            *[f"| {k} | {v} |" for k, v in sorted(went.items())],
            "",
            f"![Exp D]({png.name})",
            "",
        ]
        return "\n".join(lines)


def _plot(
    by_habit: list[tuple[str, int, int]], went: dict[str, int], sweep: Sweep, path: Path
) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 3.5), dpi=100, layout="constrained")
    ax, bx = fig.subplots(1, 2)
    ax.bar(
        [h for h, _, _ in by_habit], [k / n if n else 0 for _, k, n in by_habit], color="tab:green"
    )
    ax.axhline(0.85, color="grey", ls=":", label="paper 85 %")
    ax.set_ylim(0, 1.05)
    ax.tick_params(axis="x", labelsize=7)
    ax.set_ylabel("success rate")
    ax.legend(fontsize=8)
    ax.set_title("success by calling habit", fontsize=9)
    keys = sorted(went)
    bx.barh(keys, [went[k] for k in keys], color="tab:red")
    bx.set_title("failures: where the robot went", fontsize=9)
    fig.suptitle(
        f"p2_exp_d ({sweep.params.get('perception')}): {sweep.successes}/{sweep.completed}"
    )
    fig.savefig(path)


SCENARIO = ExpD()
