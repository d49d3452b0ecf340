"""Paper 1 across processes: three Create brains (real driver over an OI emulator's pty),
one shared PyBullet world with one HilCreate per robot (this process), election over Zenoh
on loopback (explicit tcp/127.0.0.1 endpoints, no scouting). Modelled perception: the
world sends each brain what its camera would see (UDP on 127.0.0.1); rendering three
cameras in real time on two shared cores is too slow for this test."""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("zenoh")

from hwbridge.experiments.scenarios.p1_demo import (
    GREEN_ZONE,
    HOMES,
    RED_ZONE,
    homes_facing,
)
from hwbridge.perception.p1_modelled import user_view
from hwbridge.sim.hil import HilCreate
from hwbridge.sim.person import Appearance, Person
from hwbridge.sim.world import SimWorld

ROOT = Path(__file__).resolve().parents[2]
#: The user's reaction to the glow, s (the shortest of the p1_demo population).
REACTION_S = 0.3
#: Waving this long with no command taken, the user stops and waves again, s.
RETRY_S = 6.0


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_three_brains_elect_over_zenoh_and_the_looked_at_robot_takes_a_wave() -> None:
    world = SimWorld(seed=3, renderer="tiny")
    user_xy = (0.0, HOMES[1].y_m - 2.3)
    homes = homes_facing(*user_xy)
    hils: list[HilCreate] = []
    procs: list[subprocess.Popen[str]] = []
    try:
        for i, home in enumerate(homes):
            hils.append(HilCreate(world, name=f"create{i + 1}", pose=home, seed=i, start=False))
        person = Person(world, *user_xy, math.pi / 2, appearance=Appearance(1.7))
        wt = hils[0].world_thread
        wt.start()
        target = 1  # the middle robot
        wt.call(lambda: person.look_at(homes[target].x_m, homes[target].y_m, 0.3))
        eps = [f"tcp/127.0.0.1:{free_port()}" for _ in HOMES]
        view_ports = [free_port(socket.SOCK_DGRAM) for _ in HOMES]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        for i, home in enumerate(homes):
            others = ",".join(e for j, e in enumerate(eps) if j != i)
            cmd = [
                sys.executable, "-m", "hwbridge.experiments.scenarios.p1_brain",
                "--port", hils[i].port, "--uid", str(i + 1), "--listen", eps[i],
                "--connect", others, "--fleet", f"p1test{os.getpid()}",
                "--view-port", str(view_ports[i]),
                f"--home={home.x_m},{home.y_m},{home.theta_rad}",
                f"--red={RED_ZONE[0]},{RED_ZONE[1]}",
                f"--green={GREEN_ZONE[0]},{GREEN_ZONE[1]}",
                "--duration-s", "22", "--seed", "5", "--incarnation", "1",
            ]  # fmt: skip
            procs.append(
                subprocess.Popen(
                    cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
                )
            )
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        wave: dict[str, object] = {}

        def views() -> list[bytes]:
            fx, fy, _ = person.face_center_world()
            nx, ny, _ = person.face_normal_world()
            out = []
            for h in hils:
                p = h.true_pose()
                v = user_view(
                    (p.x_m, p.y_m), p.theta_rad, (fx, fy), (nx, ny),
                    wave.get("side"), wave.get("start"),  # type: ignore[arg-type]
                )  # fmt: skip
                out.append(json.dumps(v.__dict__).encode())
            return out

        glowed_at: float | None = None
        wave_due: float | None = None
        start_pose = hils[target].true_pose()
        moved = False
        t_end = time.monotonic() + 45.0
        while time.monotonic() < t_end and not moved:
            for payload, port in zip(wt.call(views), view_ports, strict=True):
                sock.sendto(payload, ("127.0.0.1", port))
            lit = [
                i for i, h in enumerate(hils)
                if any(st.on for st in h.sim_robot.leds.state().values())
            ]  # fmt: skip
            assert len(lit) <= 1, f"two robots glow: {lit}"
            if glowed_at is None and lit:
                assert lit == [target], f"robot {lit} glows, the user looks at {target}"
                glowed_at = time.monotonic()
                wave_due = world.now() + REACTION_S
            if wave and world.now() - float(wave["start"]) > RETRY_S:  # type: ignore[arg-type]
                # no command taken (the election moved during the wave): like the p1_demo
                # users, lower the arm and wave again
                now = world.now()
                wt.call(lambda now=now: person.stop_waving(now))
                wave.clear()
                wave_due = now + 1.0
            if wave_due is not None and not wave and world.now() >= wave_due:
                # the user waves once it glows, after a reaction time (the onset gate
                # takes only a wave begun after the arm was seen at rest)
                now = world.now()
                wt.call(lambda now=now: person.wave("left", now, frequency_hz=1.5))
                wave.update(side="left", start=now)
            p = hils[target].true_pose()
            moved = math.hypot(p.x_m - start_pose.x_m, p.y_m - start_pose.y_m) > 0.25
            time.sleep(1 / 30)
        if glowed_at is None:
            for pr in procs:
                pr.terminate()
            errs = "\n---\n".join(pr.communicate(timeout=20)[1][-3000:] for pr in procs)
            raise AssertionError(f"nobody was selected; the brains said:\n{errs}")
        assert moved, "the selected robot did not drive off after the wave"
        # it drives toward the red zone: closer to it than it started
        p = hils[target].true_pose()
        d0 = math.hypot(start_pose.x_m - RED_ZONE[0], start_pose.y_m - RED_ZONE[1])
        assert math.hypot(p.x_m - RED_ZONE[0], p.y_m - RED_ZONE[1]) < d0
        for pr in procs:
            pr.terminate()
        outs = [pr.communicate(timeout=20) for pr in procs]
        for _o, err in outs:
            assert "Traceback" not in err, err
    finally:
        for pr in procs:
            if pr.poll() is None:
                pr.kill()
                pr.wait(timeout=10)
        for h in hils:
            h.close()
        world.close()
