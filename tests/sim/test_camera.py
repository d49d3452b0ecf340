"""SimCamera: geometry (pixel positions, no mirroring, up is up), sampling in sim time."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pybullet
import pytest

from hwbridge.devices import Camera
from hwbridge.errors import InvalidCommand, LifecycleError
from hwbridge.sim.camera import SimCamera
from hwbridge.sim.world import Mount, SimWorld
from hwbridge.types import HealthStatus, Image

pytestmark = pytest.mark.render

RENDERERS = ["auto", "tiny"]


@pytest.fixture(params=RENDERERS)
def world(request: pytest.FixtureRequest) -> Iterator[SimWorld]:
    with SimWorld(seed=3, renderer=request.param) as w:
        yield w


def box(w: SimWorld, pos: tuple[float, float, float], rgba: list[float], half: float = 0.05) -> int:
    c = w.client
    vis = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=[half] * 3, rgbaColor=rgba)
    return int(c.createMultiBody(0.0, -1, vis, list(pos)))


def anchor(w: SimWorld, pos: tuple[float, float, float], rpy: tuple[float, float, float]) -> int:
    c = w.client
    return int(c.createMultiBody(0.0, -1, -1, list(pos), c.getQuaternionFromEuler(rpy)))


RED, GREEN, BLUE = [1.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 1.0], [0.0, 0.0, 1.0, 1.0]


def dominant(bgr: np.ndarray) -> str:
    b, g, r = (int(v) for v in bgr)
    if r > 100 and g < 60 and b < 60:
        return "red"
    if g > 100 and r < 60 and b < 60:
        return "green"
    if b > 100 and r < 60 and g < 60:
        return "blue"
    return "other"


def test_camera_is_a_camera_device(world: SimWorld) -> None:
    cam = SimCamera(world, Mount(anchor(world, (0, 0, 1), (0, 0, 0))))
    assert isinstance(cam, Camera) and cam.kind == "camera"


def test_boxes_land_where_projected_left_is_left_up_is_up(world: SimWorld) -> None:
    # camera at z=1 looking along +x; red straight ahead, green to the left (+y), blue above
    box(world, (2.0, 0.0, 1.0), RED)
    box(world, (2.0, 0.5, 1.0), GREEN)
    box(world, (2.0, 0.0, 1.4), BLUE)
    cam = SimCamera(world, Mount(anchor(world, (0, 0, 1), (0, 0, 0))), width=320, height=240)
    world.step()
    img = cam.latest()
    assert img is not None
    assert img.data.shape == (240, 320, 3) and img.data.dtype == np.uint8
    uv = {}
    for name, p in (("red", (2.0, 0, 1.0)), ("green", (2.0, 0.5, 1.0)), ("blue", (2.0, 0, 1.4))):
        proj = cam.project(p)
        assert proj is not None
        u, v = proj
        uv[name] = (u, v)
        assert dominant(img.data[round(v), round(u)]) == name
    # the image centre is straight ahead; +y (left in the world) is left in the image,
    # +z (up) is up in the image
    assert uv["red"] == pytest.approx((159.5, 119.5))
    assert uv["green"][0] < uv["red"][0] - 50
    assert uv["blue"][1] < uv["red"][1] - 50
    # and the pinhole model agrees with the renderer: f = (w/2) / tan(hfov/2)
    f = 160 / math.tan(math.radians(30))
    assert uv["green"][0] == pytest.approx(159.5 - f * 0.5 / 2.0)
    assert img.focal_length_px == pytest.approx(f)


def test_mount_offset_and_rotation_are_applied(world: SimWorld) -> None:
    # the mount turns the camera 90 deg left and tilts it 20 deg up: it looks at +y, upwards
    target = (0.0, 2.0, 1.0 + 2.0 * math.tan(math.radians(20)))
    box(world, target, RED)
    box(world, (2.0, 0.0, 1.0), GREEN)  # straight ahead of the base: out of view now
    base = anchor(world, (0, 0, 0.5), (0, 0, 0))
    mount = Mount(base, xyz_m=(0.0, 0.0, 0.5), rpy_rad=(0.0, -math.radians(20), math.pi / 2))
    cam = SimCamera(world, mount, width=160, height=120)
    data = cam.render()
    proj = cam.project(target)
    assert proj == pytest.approx((79.5, 59.5), abs=1e-3)  # PyBullet poses are float32
    assert dominant(data[60, 80]) == "red"
    assert not np.any([dominant(px) == "green" for px in data.reshape(-1, 3)[::7]])


def test_roll_is_not_mirrored(world: SimWorld) -> None:
    # rolled +90 deg about the optical axis: world-up is the camera's left, the image's left
    box(world, (2.0, 0.0, 1.0), RED)
    box(world, (2.0, 0.0, 1.4), BLUE)
    cam = SimCamera(
        world, Mount(anchor(world, (0, 0, 1), (math.pi / 2, 0, 0))), width=160, height=160
    )
    data = cam.render()
    u, v = cam.project((2.0, 0.0, 1.4)) or (math.nan, math.nan)
    assert u < 79.5 - 20 and v == pytest.approx(79.5, abs=0.5)
    assert dominant(data[round(v), round(u)]) == "blue"


def test_project_behind_is_none(world: SimWorld) -> None:
    cam = SimCamera(world, Mount(anchor(world, (0, 0, 1), (0, 0, 0))))
    assert cam.project((-1.0, 0.0, 1.0)) is None
    assert cam.distance_to((3.0, 4.0, 1.0)) == pytest.approx(5.0)


def test_stamps_follow_rate_in_sim_time(world: SimWorld) -> None:
    cam = SimCamera(
        world, Mount(anchor(world, (0, 0, 1), (0, 0, 0))), width=32, height=24, rate_hz=30.0
    )
    assert cam.latest() is None  # nothing sampled before the first step
    stamps: list[float] = []
    for _ in range(240):  # one second at 240 Hz
        world.step()
        img = cam.latest()
        assert img is not None
        if not stamps or img.stamp_s != stamps[-1]:
            stamps.append(img.stamp_s)
        assert img.stamp_s <= world.now() + 1e-12
    dt = world.dt
    # sample k is due at the first step whose time is >= k/30: 30 Hz divides 240 Hz
    expected = [dt] + [8 * k * dt for k in range(1, 31)]
    assert stamps == pytest.approx(expected, abs=1e-12)
    assert cam.renders == len(stamps)  # lazy: one render per sample, however often polled


def test_rate_that_does_not_divide_physics_jitters_less_than_a_step(world: SimWorld) -> None:
    cam = SimCamera(
        world, Mount(anchor(world, (0, 0, 1), (0, 0, 0))), width=16, height=12, rate_hz=7.0
    )
    stamps: list[float] = []
    for _ in range(480):
        world.step()
        img = cam.latest()
        assert img is not None
        if not stamps or img.stamp_s != stamps[-1]:
            stamps.append(img.stamp_s)
    assert len(stamps) == 15  # samples k = 0..14 due by t = 2 s
    for k, s in enumerate(stamps):
        assert k / 7.0 - 1e-9 <= s < k / 7.0 + world.dt + 1e-9


def test_lazy_camera_renders_nothing_unless_read(world: SimWorld) -> None:
    cam = SimCamera(world, Mount(anchor(world, (0, 0, 1), (0, 0, 0))), width=32, height=24)
    world.run_for(1.0)
    assert cam.renders == 0
    img = cam.latest()
    assert img is not None and cam.renders == 1
    assert img.stamp_s == pytest.approx(1.0)  # the last sample (30 Hz divides 240 Hz)
    assert cam.latest() is img and cam.renders == 1


def test_eager_camera_renders_the_sampled_instant(world: SimWorld) -> None:
    c = world.client
    uid = box(world, (2.0, 0.0, 1.0), RED)
    cam = SimCamera(
        world,
        Mount(anchor(world, (0, 0, 1), (0, 0, 0))),
        width=64,
        height=48,
        rate_hz=10.0,
        mode="eager",
    )
    moved = False

    def move_after_sample(now: float) -> None:
        nonlocal moved
        if not moved and now > 0.05:  # after sample 0 (t = dt), before sample 1 (t = 0.1)
            c.resetBasePositionAndOrientation(uid, [2.0, 10.0, 1.0], [0, 0, 0, 1])
            moved = True

    world.step()
    world.add_pre_step(move_after_sample)
    world.run_for(0.06)
    img = cam.latest()
    assert img is not None and img.stamp_s == pytest.approx(world.dt)
    # the eager frame shows the box where it was at the sample, although it has moved since
    assert dominant(img.data[24, 32]) == "red"
    assert cam.renders == 1
    world.run_for(0.05)
    img2 = cam.latest()
    assert img2 is not None and img2.stamp_s == pytest.approx(0.1)
    assert dominant(img2.data[24, 32]) != "red"


def test_frames_are_repeatable(world: SimWorld) -> None:
    box(world, (2.0, 0.0, 1.0), RED)
    cam = SimCamera(world, Mount(anchor(world, (0, 0, 1), (0, 0, 0))), width=64, height=48)
    first = cam.render()  # the EGL shadow map warm-up is hidden from callers
    assert np.array_equal(first, cam.render())


def test_image_metadata(world: SimWorld) -> None:
    cam = SimCamera(
        world,
        Mount(anchor(world, (0, 0, 1), (0, 0, 0))),
        width=80,
        height=40,
        hfov_rad=math.radians(90),
        frame_id="kinect_rgb",
    )
    world.step()
    img = cam.latest()
    assert isinstance(img, Image)
    assert (img.width, img.height, img.frame_id) == (80, 40, "kinect_rgb")
    assert img.horizontal_fov_rad == pytest.approx(math.radians(90))
    assert img.focal_length_px == pytest.approx(cam.intrinsics.fx_px) == pytest.approx(40.0)
    assert cam.vfov_rad == pytest.approx(2 * math.atan(0.5))
    assert cam.intrinsics.matrix()[0, 2] == pytest.approx(39.5)
    assert img.data.flags["C_CONTIGUOUS"]


def test_snapshot_restores_sampling(world: SimWorld) -> None:
    cam = SimCamera(world, Mount(anchor(world, (0, 0, 1), (0, 0, 0))), width=16, height=12)
    world.run_for(0.5)
    snap = world.snapshot()
    a = cam.latest()
    world.run_for(0.5)
    assert cam.latest().stamp_s == pytest.approx(1.0)  # type: ignore[union-attr]
    world.restore(snap)
    b = cam.latest()
    assert a is not None and b is not None and b.stamp_s == a.stamp_s == pytest.approx(0.5)
    world.run_for(0.1)
    assert cam.latest().stamp_s == pytest.approx(0.6)  # type: ignore[union-attr]


def test_health_and_close(world: SimWorld) -> None:
    cam = SimCamera(world, Mount(anchor(world, (0, 0, 1), (0, 0, 0))), width=16, height=12)
    assert cam.health().status is HealthStatus.STALE
    world.step(3)
    h = cam.health()
    assert h.ok and h.age_s == pytest.approx(2 * world.dt)
    cam.close()
    cam.close()
    assert cam.health().status is HealthStatus.FAULTED
    with pytest.raises(LifecycleError):
        cam.latest()
    world.step()  # the hook is gone: stepping still works


def test_closed_world_raises(world: SimWorld) -> None:
    cam = SimCamera(world, Mount(anchor(world, (0, 0, 1), (0, 0, 0))), width=16, height=12)
    world.close()
    with pytest.raises(LifecycleError):
        cam.latest()


@pytest.mark.parametrize(
    "kwargs",
    [
        {"width": 0},
        {"height": -1},
        {"hfov_rad": 0.0},
        {"hfov_rad": math.pi},
        {"near_m": 0.0},
        {"near_m": 5.0, "far_m": 1.0},
        {"rate_hz": 0.0},
        {"mode": "sometimes"},
        {"light_direction": (0.0, 0.0, 0.0)},
    ],
)
def test_bad_arguments(world: SimWorld, kwargs: dict[str, object]) -> None:
    mount = Mount(anchor(world, (0, 0, 1), (0, 0, 0)))
    with pytest.raises((InvalidCommand, ValueError)):
        SimCamera(world, mount, **kwargs)  # type: ignore[arg-type]


def test_light_direction_is_honoured(world: SimWorld) -> None:
    box(world, (2.0, 0.0, 1.0), [0.8, 0.8, 0.8, 1.0], half=0.3)
    mount = Mount(anchor(world, (0, 0, 1), (0, 0, 0)))
    lit = SimCamera(world, mount, width=64, height=48, light_direction=(-1.0, 0.0, 0.2))
    unlit = SimCamera(world, mount, width=64, height=48, light_direction=(1.0, 0.0, 0.2))
    # the face of the box towards the camera is brighter when the light is behind the camera
    front_lit = float(lit.render()[20:28, 28:36].mean())
    front_unlit = float(unlit.render()[20:28, 28:36].mean())
    assert front_lit > front_unlit + 20, (front_lit, front_unlit)


def test_egl_camera_refuses_to_draw_from_another_thread() -> None:
    """EGL's GL context belongs to the thread that built the world (a first frame drawn
    from another thread has crashed the process): the camera says so instead."""
    import threading

    from hwbridge.sim.world import egl_available

    if not egl_available():
        pytest.skip("no EGL on this machine")
    with SimWorld(seed=0, renderer="egl") as w:
        body = w.client.createMultiBody(0.0, -1, -1, [0.0, 0.0, 0.5])
        cam = SimCamera(w, Mount(body), width=32, height=24)
        errors: list[BaseException] = []

        def draw() -> None:
            try:
                cam.render()
            except LifecycleError as e:
                errors.append(e)

        t = threading.Thread(target=draw)
        t.start()
        t.join(timeout=30.0)
        assert len(errors) == 1 and "thread that built the world" in str(errors[0])
        assert cam.render().shape == (24, 32, 3)  # the builder's thread draws
