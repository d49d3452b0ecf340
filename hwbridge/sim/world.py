"""A simulated world: one PyBullet physics client, a fixed step, a seed and a clock.

Rules this module enforces (see ``firmware_notes/sim_fidelity.md``):

* one :class:`pybullet_utils.bullet_client.BulletClient` per world, in DIRECT mode, never the
  global ``pybullet`` state, so several worlds live in one process without interfering;
* a fixed physics step, stepped by hand; :attr:`SimWorld.clock` advances only when the world
  steps, and the time after ``n`` steps is exactly ``n * dt``; optionally Bullet subdivides
  each step into ``physics_substeps`` solver steps (the hooks, and so every Python-side model,
  run once a world step: see :class:`SimWorld`);
* one :class:`numpy.random.Generator`, seeded, feeds all noise and scene generation
  (:attr:`SimWorld.rng`; components derive their own streams with :meth:`SimWorld.spawn_rng`
  so that adding a sensor does not shift another's noise);
* the renderer is pinned at construction: the EGL plugin when libEGL is present (loaded
  *before* any body, or bodies are invisible), TinyRenderer otherwise.

The same seed and the same commands give bit-identical trajectories, in one process or
across processes.
"""

from __future__ import annotations

import contextlib
import ctypes.util
import functools
import importlib.util
import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, Protocol

import numpy as np
import pybullet
import pybullet_data
from pybullet_utils import bullet_client

from hwbridge._stdio import quiet_c_output, verbose_sim
from hwbridge.clock import SimClock
from hwbridge.errors import BackendNotAvailable, ConfigError, LifecycleError

if TYPE_CHECKING:
    from hwbridge.sim.sound_emitters import SoundEmitter

__all__ = ["Mount", "Periodic", "SimWorld", "Snapshot", "Stateful", "egl_available"]

_log = logging.getLogger(__name__)

RendererName = Literal["auto", "egl", "tiny"]


def egl_available() -> bool:
    """True when the pybullet EGL renderer plugin and a libEGL are both present."""
    return (
        importlib.util.find_spec("eglRenderer") is not None
        and ctypes.util.find_library("EGL") is not None
    )


class Stateful(Protocol):
    """A component with state outside PyBullet that a snapshot must capture."""

    def get_state(self) -> Any:
        """Return a copy of the component's state."""
        ...

    def set_state(self, state: Any) -> None:
        """Restore a state returned by :meth:`get_state`."""
        ...


@dataclass(frozen=True)
class Snapshot:
    """A restorable copy of a world's state (physics, clock, random streams, components)."""

    bullet_state_id: int
    steps: int
    rng_states: tuple[Any, ...]
    components: tuple[Any, ...]


@dataclass(frozen=True)
class Mount:
    """Where a sensor sits: a body link and an offset in that link's frame.

    Args:
        body_uid: PyBullet body id.
        link_index: link index, -1 for the base.
        xyz_m: offset, metres, in the link frame (x forward, y left, z up).
        rpy_rad: roll, pitch, yaw of the sensor frame relative to the link, radians.
    """

    body_uid: int
    link_index: int = -1
    xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)


class Periodic:
    """Decides when a sensor running at ``rate_hz`` takes its next sample in sim time.

    Sample ``k`` is due at the first physics step whose time is ``>= k / rate_hz``; the
    sample's stamp is that step's time. When the rate does not divide the physics rate the
    stamps jitter by less than one physics step, as a real sensor's do against a host clock.
    """

    def __init__(self, rate_hz: float, start_s: float = 0.0) -> None:
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ConfigError(f"rate_hz must be finite and > 0, got {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        self._k = math.ceil(start_s * rate_hz - 1e-9)

    def due(self, now_s: float) -> bool:
        """True (once) when a sample is due at ``now_s``; then waits for the next one."""
        if now_s + 1e-9 >= self._k / self.rate_hz:
            # skip samples that fell entirely between two calls
            self._k = math.floor(now_s * self.rate_hz + 1e-9) + 1
            return True
        return False

    def get_state(self) -> int:
        return self._k

    def set_state(self, state: int) -> None:
        self._k = int(state)


class _WorldClient(bullet_client.BulletClient):  # type: ignore[misc]  # untyped base
    """The world's :class:`~pybullet_utils.bullet_client.BulletClient`, with each bound
    function built once.

    ``BulletClient.__getattr__`` builds a new ``functools.partial(fn, physicsClientId=id)``
    on every attribute access (about 0.7 µs per PyBullet call, several calls per robot per
    physics step). This keeps the first one in the instance ``__dict__``, so later look-ups
    are plain attribute reads.

    The cache cannot outlive the connection: :meth:`disconnect` empties it *before*
    disconnecting, so afterwards every call is rebuilt with ``physicsClientId=-1`` and
    raises ``pybullet.error`` as a plain ``BulletClient`` does. That matters because PyBullet
    reuses client ids: a cached partial of a closed world would otherwise drive the next
    world that gets the same id. The cache is per instance, and the instance belongs to one
    :class:`SimWorld`. (A bound function that a caller copies out of the client keeps its id
    either way, exactly as with a plain ``BulletClient``.)
    """

    def __getattr__(self, name: str) -> Any:
        attr = super().__getattr__(name)
        if isinstance(attr, functools.partial):
            self.__dict__[name] = attr
        return attr

    def disconnect(self) -> None:
        """Drop the cached functions, then disconnect (raises ``pybullet.error`` if the
        connection is already gone)."""
        for name in [k for k, v in self.__dict__.items() if isinstance(v, functools.partial)]:
            del self.__dict__[name]
        client: int = self.__dict__["_client"]
        self._client = -1
        pybullet.disconnect(physicsClientId=client)


StepHook = Callable[[float], None]


@dataclass
class _Hooks:
    pre: list[StepHook] = field(default_factory=list)
    post: list[StepHook] = field(default_factory=list)


class SimWorld:
    """A PyBullet world stepped at a fixed rate.

    Args:
        seed: seeds :attr:`rng` (all noise and scene generation).
        physics_hz: world step rate, Hz (the step :attr:`dt` is ``1 / physics_hz``): the
            clock's tick and the rate of the pre- and post-step hooks (motor commands,
            tyre forces, kinematic people, sensor schedules).
        physics_substeps: Bullet solver steps per world step (``numSubSteps``): the
            contact and joint solver runs at ``physics_hz * physics_substeps`` Hz while the
            hooks run at ``physics_hz``. Forces a pre-step hook applies act over all the
            substeps of its step (Bullet clears them after the last); velocity-motor targets
            hold. ``SimWorld(physics_hz=60, physics_substeps=4)`` keeps the default 240 Hz
            solver and runs the Python side a quarter as often (what that does to the
            Husky's and the Create's drive is measured in ``firmware_notes/sim_fidelity.md``
            and ``benchmarks/calibrate_drive.py --substeps``).
        renderer: ``"auto"`` (EGL when available, else TinyRenderer), ``"egl"`` (raise if
            unavailable) or ``"tiny"``.
        ground: load ``pybullet_data``'s ``plane.urdf`` as the floor.
        gravity_m_s2: gravity along -z, m/s².
        verbose: let pybullet's C-level messages (the EGL plugin's ``GL_*`` lines, "Destroy
            EGL OpenGL window") reach the terminal. ``None``: only when the environment
            variable ``HWBRIDGE_VERBOSE_SIM`` is set (which also shows pybullet's import
            banner, printed before any world exists). Otherwise they are logged at DEBUG
            level on ``hwbridge.stdio``.

    Use as a context manager, or call :meth:`close`. A constructor that fails half-way
    disconnects the client it opened.

    Raises:
        ConfigError: a non-finite or non-positive ``physics_hz``, ``physics_substeps`` not an
            int >= 1, or an unknown renderer.
        BackendNotAvailable: ``renderer="egl"`` without libEGL or the EGL plugin.
    """

    def __init__(
        self,
        seed: int = 0,
        physics_hz: float = 240.0,
        renderer: RendererName = "auto",
        ground: bool = True,
        gravity_m_s2: float = 9.81,
        verbose: bool | None = None,
        physics_substeps: int = 1,
    ) -> None:
        if not (math.isfinite(physics_hz) and physics_hz > 0):
            raise ConfigError(f"physics_hz must be finite and > 0, got {physics_hz!r}")
        if isinstance(physics_substeps, bool) or not (
            isinstance(physics_substeps, int) and physics_substeps >= 1
        ):
            raise ConfigError(f"physics_substeps must be an int >= 1, got {physics_substeps!r}")
        if renderer not in ("auto", "egl", "tiny"):
            raise ConfigError(f"renderer must be 'auto', 'egl' or 'tiny', got {renderer!r}")
        if renderer == "egl" and not egl_available():
            raise BackendNotAvailable(
                "renderer='egl' asked for but libEGL or the eglRenderer plugin is missing; "
                "use renderer='tiny'"
            )
        self._quiet = not (verbose if verbose is not None else verbose_sim())
        self.seed = int(seed)
        self.dt = 1.0 / float(physics_hz)
        #: Bullet solver steps per world step (the solver's step is ``dt / physics_substeps``).
        self.physics_substeps = int(physics_substeps)
        self._seed_seq = np.random.SeedSequence(self.seed)
        self.rng: np.random.Generator = np.random.default_rng(self._seed_seq.spawn(1)[0])
        self._rngs: list[np.random.Generator] = [self.rng]
        self._stateful: list[Stateful] = []
        self._hooks = _Hooks()
        #: Sound sources the simulated microphones hear (see :mod:`hwbridge.sim.sound_emitters`).
        self.sound_emitters: list[SoundEmitter] = []
        self._closed = False
        self._saved_states: set[int] = set()
        self._stepper: threading.Thread | None = None
        #: the thread that built the world: the only one the EGL renderer draws on
        self.builder_thread_id = threading.get_ident()
        self.renderer_name: Literal["egl", "tiny"] = (
            "egl" if renderer == "egl" or (renderer == "auto" and egl_available()) else "tiny"
        )
        with quiet_c_output(self._quiet):
            #: The world's PyBullet client (a ``BulletClient``: ``world.client.fn(...)``
            #: calls ``pybullet.fn(..., physicsClientId=...)``). Do not disconnect it;
            #: :meth:`close` does.
            self.client: Any = _WorldClient(connection_mode=pybullet.DIRECT)
        try:
            self._setup(float(gravity_m_s2), ground)
        except BaseException:
            self._closed = True
            self._disconnect()
            raise
        self.clock = SimClock(self.dt, stepper=self.step)

    def _setup(self, gravity_m_s2: float, ground: bool) -> None:
        """Everything after connecting (the constructor disconnects if this raises)."""
        c = self.client
        if self.renderer_name == "egl":
            spec = importlib.util.find_spec("eglRenderer")
            if spec is None or spec.origin is None:
                raise BackendNotAvailable("the eglRenderer plugin has no file to load")
            with quiet_c_output(self._quiet, "the EGL renderer plugin"):
                plugin = c.loadPlugin(spec.origin, "_eglRendererPlugin")
            if plugin < 0:
                _log.warning("EGL plugin failed to load; falling back to TinyRenderer")
                self.renderer_name = "tiny"
        c.setAdditionalSearchPath(pybullet_data.getDataPath())
        c.setRealTimeSimulation(0)
        c.setTimeStep(self.dt)
        if self.physics_substeps > 1:
            c.setPhysicsEngineParameter(fixedTimeStep=self.dt, numSubSteps=self.physics_substeps)
        c.setGravity(0.0, 0.0, -gravity_m_s2)
        # Cone friction makes skid-steer turning depend on the turn rate (measured: the
        # Husky's effective track swung from 1.26 to 2.64 m); box friction keeps it constant.
        c.setPhysicsEngineParameter(deterministicOverlappingPairs=1, enableConeFriction=0)
        self.ground_uid: int | None = c.loadURDF("plane.urdf") if ground else None

    # -- properties --------------------------------------------------------------------------
    @property
    def renderer(self) -> int:
        """The PyBullet renderer flag to pass to ``getCameraImage``."""
        return int(
            pybullet.ER_BULLET_HARDWARE_OPENGL
            if self.renderer_name == "egl"
            else pybullet.ER_TINY_RENDERER
        )

    def now(self) -> float:
        """Simulated time, seconds."""
        return self.clock.now()

    def spawn_rng(self) -> np.random.Generator:
        """A new random stream derived from the world's seed (captured by snapshots).

        Components created in the same order get the same streams in every run.
        """
        g = np.random.default_rng(self._seed_seq.spawn(1)[0])
        self._rngs.append(g)
        return g

    # -- hooks -------------------------------------------------------------------------------
    def add_pre_step(self, hook: StepHook) -> None:
        """Run ``hook(now_s)`` before every physics step (apply motor commands here)."""
        self._hooks.pre.append(hook)

    def add_post_step(self, hook: StepHook) -> None:
        """Run ``hook(now_s)`` after every physics step (sample sensors here)."""
        self._hooks.post.append(hook)

    def remove_hook(self, hook: StepHook) -> None:
        """Remove a hook added by :meth:`add_pre_step` or :meth:`add_post_step`."""
        for lst in (self._hooks.pre, self._hooks.post):
            while hook in lst:
                lst.remove(hook)

    def register_stateful(self, component: Stateful) -> None:
        """Include ``component``'s state in :meth:`snapshot` / :meth:`restore`."""
        self._stateful.append(component)

    def unregister_stateful(self, component: Stateful) -> None:
        """Stop capturing ``component`` (call from its ``close``). Snapshots taken while it
        was registered can no longer be restored (:meth:`restore` raises)."""
        self._stateful = [c for c in self._stateful if c is not component]

    # -- stepping ----------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance the world by ``n`` physics steps."""
        if self._closed:
            raise LifecycleError("the world is closed")
        c = self.client
        pre, post = self._hooks.pre, self._hooks.post
        for _ in range(n):
            now = self.clock.now()
            for h in pre:
                h(now)
            c.stepSimulation()
            self.clock._advance()
            now = self.clock.now()
            for h in post:
                h(now)

    def run_for(self, duration_s: float) -> None:
        """Step for ``duration_s`` seconds (rounded to whole steps)."""
        self.step(max(0, round(duration_s / self.dt)))

    # -- snapshots ---------------------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        """Capture physics, clock, random streams and registered components.

        The physics part is a pybullet saved state held by the world until
        :meth:`release` (or :meth:`close`) removes it; release snapshots you no longer need
        when you take many.
        """
        if self._closed:
            raise LifecycleError("the world is closed")
        state_id = int(self.client.saveState())
        self._saved_states.add(state_id)
        return Snapshot(
            bullet_state_id=state_id,
            steps=self.clock.steps,
            rng_states=tuple(g.bit_generator.state for g in self._rngs),
            components=tuple(c.get_state() for c in self._stateful),
        )

    def restore(self, snap: Snapshot) -> None:
        """Return to a state captured by :meth:`snapshot` in this world.

        Raises:
            LifecycleError: the world is closed, the snapshot was released (or taken in
                another world), or the world's components changed since it was taken.
        """
        if self._closed:
            raise LifecycleError("the world is closed")
        if snap.bullet_state_id not in self._saved_states:
            raise LifecycleError("this snapshot was released, or taken in another world")
        if len(snap.rng_states) > len(self._rngs) or len(snap.components) != len(self._stateful):
            raise LifecycleError("snapshot was taken with different components in the world")
        self.client.restoreState(stateId=snap.bullet_state_id)
        self.clock._set_steps(snap.steps)
        for g, st in zip(self._rngs, snap.rng_states, strict=False):
            g.bit_generator.state = st
        for comp, st in zip(self._stateful, snap.components, strict=True):
            comp.set_state(st)

    def release(self, snap: Snapshot) -> None:
        """Remove ``snap``'s pybullet saved state; it can no longer be restored. Idempotent."""
        if snap.bullet_state_id in self._saved_states and not self._closed:
            self._saved_states.discard(snap.bullet_state_id)
            self.client.removeState(snap.bullet_state_id)

    @property
    def saved_states(self) -> int:
        """Number of pybullet saved states this world holds (snapshots not released)."""
        return len(self._saved_states)

    # -- geometry helpers --------------------------------------------------------------------
    def joint_and_link_indices(self, body_uid: int) -> tuple[dict[str, int], dict[str, int]]:
        """Joint index by joint name and link index by link name for a loaded body
        (a link's index is that of the joint that carries it)."""
        c = self.client
        joints: dict[str, int] = {}
        links: dict[str, int] = {}
        for j in range(c.getNumJoints(body_uid)):
            info = c.getJointInfo(body_uid, j)
            joints[info[1].decode()] = j
            links[info[12].decode()] = j
        return joints, links

    def mount_pose(
        self, mount: Mount
    ) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
        """World position and orientation (xyzw quaternion) of a mount now."""
        c = self.client
        if mount.link_index < 0:
            pos, orn = c.getBasePositionAndOrientation(mount.body_uid)
        else:
            st = c.getLinkState(mount.body_uid, mount.link_index, computeForwardKinematics=1)
            pos, orn = st[4], st[5]
        off_orn = c.getQuaternionFromEuler(mount.rpy_rad)
        wpos, worn = c.multiplyTransforms(pos, orn, mount.xyz_m, off_orn)
        return tuple(wpos), tuple(worn)

    # -- lifecycle ---------------------------------------------------------------------------
    def quiet_c_output(self, label: str = "pybullet") -> contextlib.AbstractContextManager[None]:
        """A block in which pybullet's C-level messages are caught (logged at DEBUG), unless
        this world is verbose (see the ``verbose`` argument); for calls that print, such
        as the EGL renderer's first frames."""
        return quiet_c_output(self._quiet, label)

    def attach_stepper(self, thread: threading.Thread | None) -> None:
        """Record the thread that owns this world from now on (``None``: nobody), so that
        :meth:`close` refuses to touch pybullet while it runs (used by
        :class:`~hwbridge.sim.realtime.WorldThread`)."""
        self._stepper = thread

    def close(self) -> None:
        """Remove the saved states and disconnect the physics client. Idempotent.

        Raises:
            LifecycleError: another thread (a :class:`~hwbridge.sim.realtime.WorldThread`
                that did not stop) still steps this world; pybullet is left untouched, so
                close again once it has stopped.
        """
        if self._closed:
            return
        stepper = self._stepper
        if stepper is not None and stepper.is_alive() and stepper is not threading.current_thread():
            raise LifecycleError(
                f"cannot close the world: thread {stepper.name!r} still steps it "
                "(close its WorldThread first)"
            )
        self._closed = True
        for state_id in sorted(self._saved_states):
            with contextlib.suppress(pybullet.error):
                self.client.removeState(state_id)
        self._saved_states.clear()
        self._disconnect()

    def _disconnect(self) -> None:
        with quiet_c_output(self._quiet), contextlib.suppress(pybullet.error):
            self.client.disconnect()

    @property
    def closed(self) -> bool:
        """True after :meth:`close`."""
        return self._closed

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
