"""Real-time factor of the ``p1_demo`` scenario in both perception modes (prints, asserts nothing).

RTF = simulated seconds / wall seconds of whole trials (world build, run, scoring), modelled
and rendered alternating so that machine load hits both alike. Beside it, simulated seconds
per CPU second of the worker process (``time.process_time``), which a shared machine's load
disturbs much less than wall time (PyBullet's step and TinyRenderer run on one thread;
OpenCV's Haar may use both cores, so in the rendered mode CPU seconds can exceed wall
seconds even on an idle machine). Goals (issue #8): >= 20x
modelled, >= 0.5x rendered on 2 cores.

* modelled: full tasks (``--tasks`` of participant 0, default 2), 10 Hz control, face
  scores and gestures drawn from the shipped calibrated model;
  the physics of three Creates and a person (60 Hz, p1_demo's default) and their per-step
  sensors are what it costs.
* rendered: the first ``--rendered-s`` seconds of a task, 30 Hz control, three 640 x 480
  cameras rendered by p1_demo's default renderer (TinyRenderer; ``--renderer``
  overrides it in every tree), Haar + Kalman face tracker
  (searching around the tracked face), optical flow + AdaBoost.MH on the selected robot's
  frames; each tick's Haar searches run on a worker thread while the next frame renders.

Before / after. ``--compare REV`` (repeatable) also runs the same trials on git revision
``REV`` of this repository (extracted with ``git archive`` into a temporary directory),
each tree in its own worker process (imports done before the clock starts), trees and
modes interleaved in every repeat, so the figures are side by side from one run. It
prints each tree's RTF and whether its trials' scores equal the current tree's.

Usage: ``python benchmarks/p1_demo_rtf.py [--repeats 2] [--tasks 2] [--rendered-s 4]
[--compare REV ...] [--modes modelled rendered] [--physics-hz HZ] [--renderer R]``;
``--drive-rates 240 120 60`` prints how far a Create's true pose on a fixed 7.5 s course
(straight, turn on the spot, arcs) drifts from the 240 Hz one at lower physics rates.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
MODES = ("modelled", "rendered")
#: What the scenario imports lazily in its first trial (loaded before the clock starts).
_IMPORTS = (
    "hwbridge.perception.face",
    "hwbridge.perception.gesture",
    "hwbridge.perception.p1_modelled",
    "hwbridge.perception.localiser",
    "hwbridge.perception.marker_observers",
    "hwbridge.perception.markers",
    "hwbridge.behaviours.select_and_command",
    "hwbridge.behaviours.zone_navigation",
    "hwbridge.fleet.sim",
    "hwbridge.sim.robot",
    "hwbridge.sim.scene",
    "hwbridge.sim.person",
    "hwbridge.sim.camera",
    "hwbridge.sim.world",
)


def _trials(mode: str, args: argparse.Namespace) -> list[tuple[int, dict[str, object]]]:
    base: dict[str, object] = {"perception": mode, "dist_min_m": 2.0, "dist_max_m": 3.0}
    if args.physics_hz:
        base["physics_hz"] = args.physics_hz
    if args.renderer:
        base["renderer"] = args.renderer
    if mode == "modelled":
        n = max(args.tasks, 1)
        return [(i, {**base, "tasks_per_participant": n}) for i in range(n)]
    return [(0, {**base, "tasks_per_participant": 1, "timeout_s": args.rendered_s})]


def _worker(args: argparse.Namespace) -> None:
    """Run one mode's trials in this process's tree; print JSON."""
    import importlib

    from hwbridge.experiments.scenario import get_scenario

    for mod in _IMPORTS:
        # imports are not the scenario's cost (trials in a sweep share a worker's imports)
        with contextlib.suppress(ImportError):  # an older tree may lack some
            importlib.import_module(mod)
    sc = get_scenario("p1_demo")
    sim = wall = cpu = 0.0
    scores = []
    for index, params in _trials(args.mode, args):
        t0, c0 = time.perf_counter(), time.process_time()
        r = sc.execute(sc.context(index, 7, params=params))  # type: ignore[arg-type]
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
        if r.status == "error":
            raise SystemExit(f"{args.mode} trial {index} errored:\n{r.error}")
        sim += r.sim_time_s
        scores.append(
            {
                "success": bool(r.success),
                "sim_time_s": r.sim_time_s,
                "metrics": {
                    k: (None if isinstance(v, float) and math.isnan(v) else v)
                    for k, v in sorted(r.metrics.items())
                },
            }
        )
    print(json.dumps({"sim": sim, "wall": wall, "cpu": cpu, "scores": scores}))


#: The drive course of ``--drive-rates``: (v m/s, w rad/s, seconds) at 10 Hz control.
COURSE = ((0.3, 0.0, 2.0), (0.0, 1.5, 1.5), (0.25, 0.8, 2.0), (0.1, -2.0, 1.0), (0.0, 0.0, 1.0))


def _drive_rates(rates: list[float]) -> None:
    """True pose of a Create after each leg of :data:`COURSE` at each physics rate, and its
    largest distance from the first rate's (exact encoders, p1_demo's 7 x 10 m room)."""
    from hwbridge.sim.robot import open_sim_create
    from hwbridge.sim.scene import build_room
    from hwbridge.sim.world import SimWorld
    from hwbridge.types import Pose2D

    res: dict[float, list[tuple[float, float, float]]] = {}
    for hz in rates:
        with SimWorld(seed=1, physics_hz=hz) as w:
            build_room(w, 7.0, 10.0)
            with open_sim_create(w, name="c", pose=Pose2D(0, 0, 0), odom_noise=False) as r:
                w.run_for(0.3)
                poses = []
                for v, om, dur in COURSE:
                    for _ in range(round(dur * 10)):
                        r.drive.set_velocity(v, om)
                        w.run_for(0.1)
                    g = r.drive.ground_truth()  # type: ignore[attr-defined]
                    poses.append((g.x_m, g.y_m, g.theta_rad))
                res[hz] = poses
    ref = res[rates[0]]
    print(f"Create drive course ({sum(d for *_, d in COURSE):g} s), true pose vs {rates[0]:g} Hz:")
    for hz, ps in res.items():
        dp = max(math.hypot(a[0] - b[0], a[1] - b[1]) for a, b in zip(ps, ref, strict=True))
        dth = max(
            abs(math.degrees(math.remainder(a[2] - b[2], 2 * math.pi)))
            for a, b in zip(ps, ref, strict=True)
        )
        print(f"  {hz:6g} Hz: max position difference {dp * 1e3:5.1f} mm, heading {dth:4.2f} deg")


def _run(tree: Path, mode: str, args: argparse.Namespace) -> dict[str, Any]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--mode", mode]
    cmd += ["--tasks", str(args.tasks), "--rendered-s", str(args.rendered_s)]
    cmd += ["--physics-hz", str(args.physics_hz)]
    if args.renderer:
        cmd += ["--renderer", args.renderer]
    out = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"worker for {tree} ({mode}) failed:\n{out.stderr[-3000:]}")
    result: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def _extract(rev: str, into: Path) -> Path:
    dest = into / rev.replace("/", "_")
    dest.mkdir()
    blob = subprocess.run(
        ["git", "-C", str(REPO), "archive", "--format=tar", rev],
        capture_output=True,
        check=True,
    ).stdout
    tar_path = into / "tree.tar"
    tar_path.write_bytes(blob)
    with tarfile.open(tar_path) as tar:
        tar.extractall(dest, filter="data")
    return dest


def _common_metrics(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> bool:
    """Same success, sim time and values of the metrics both trees report."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        if x["success"] != y["success"] or x["sim_time_s"] != y["sim_time_s"]:
            return False
        keys = set(x["metrics"]) & set(y["metrics"])
        if any(x["metrics"][k] != y["metrics"][k] for k in keys):
            return False
    return True


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--tasks", type=int, default=2)
    ap.add_argument("--rendered-s", type=float, default=4.0)
    ap.add_argument("--compare", action="append", default=[], metavar="REV")
    ap.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES))
    ap.add_argument(
        "--physics-hz",
        type=float,
        default=0.0,
        help="override p1_demo's physics_hz in every tree (0: each tree's own default); "
        "the same rate in both trees makes their scores comparable bit for bit",
    )
    ap.add_argument(
        "--renderer",
        choices=("tiny", "egl", "auto"),
        default="",
        help="override p1_demo's renderer in every tree (default: each tree's own)",
    )
    ap.add_argument(
        "--drive-rates",
        type=float,
        nargs="+",
        metavar="HZ",
        help="instead: drive one Create over a fixed course at these physics rates and print "
        "how far its true pose gets from the first rate's (p1_demo's physics_hz choice)",
    )
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--mode", choices=MODES, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        _worker(args)
        return
    if args.drive_rates:
        _drive_rates(args.drive_rates)
        return
    with tempfile.TemporaryDirectory(prefix="p1rtf-") as tmp:
        trees = {"current": REPO}
        for rev in args.compare:
            trees[rev] = _extract(rev, Path(tmp))
        rtf: dict[tuple[str, str], list[float]] = {}
        tot: dict[tuple[str, str], list[float]] = {}
        scores: dict[tuple[str, str], list[dict[str, Any]]] = {}
        crtf: dict[tuple[str, str], list[float]] = {}
        names = list(trees)
        for rep in range(args.repeats):
            order = names if rep % 2 == 0 else names[::-1]
            modes = args.modes if rep % 2 == 0 else args.modes[::-1]
            for mode in modes:
                for name in order:
                    r = _run(trees[name], mode, args)
                    rtf.setdefault((name, mode), []).append(r["sim"] / r["wall"])
                    crtf.setdefault((name, mode), []).append(r["sim"] / r["cpu"])
                    t = tot.setdefault((name, mode), [0.0, 0.0])
                    t[0] += r["sim"]
                    t[1] += r["wall"]
                    scores[(name, mode)] = r["scores"]
    print(
        f"p1_demo real-time factor, {args.repeats} repeats (median of per-repeat RTF), "
        f"load average at the end {os.getloadavg()[0]:.1f}"
    )
    for mode, goal in (("modelled", 20.0), ("rendered", 0.5)):
        if mode not in args.modes:
            continue
        print(f"  {mode} (goal >= {goal}x):")
        for name in names:
            k = (name, mode)
            same = (
                ""
                if name == "current"
                else (
                    "; scores equal current's"
                    if _common_metrics(scores[k], scores[("current", mode)])
                    else "; scores differ from current's"
                )
            )
            print(
                f"    {name:>12s} RTF {statistics.median(rtf[k]):6.2f}x, per CPU second "
                f"{statistics.median(crtf[k]):6.2f}x  ({tot[k][0]:.1f} sim s in {tot[k][1]:.1f} "
                f"wall s; per repeat {', '.join(f'{x:.2f}' for x in rtf[k])}{same})"
            )
    cur = {m: statistics.median(rtf[("current", m)]) for m in args.modes}
    ccur = {m: statistics.median(crtf[("current", m)]) for m in args.modes}
    if len(cur) == 2:
        print(f"  current modelled / rendered: {cur['modelled'] / cur['rendered']:.1f}x")
    for name in names[1:]:
        ratio = ", ".join(
            f"{m} {cur[m] / statistics.median(rtf[(name, m)]):.2f}x (per CPU s "
            f"{ccur[m] / statistics.median(crtf[(name, m)]):.2f}x)"
            for m in args.modes
        )
        print(f"  current / {name}: {ratio}")


if __name__ == "__main__":
    main()
