"""hire for Python: the three simulated contact tasks of ``hire-sim`` as Gymnasium
environments, the scripted experts as policies, demonstration datasets as NumPy arrays and
the IME's manifolds and Clarabel projection.

Everything that computes is Rust (``hire._hire``); this module only declares the Gymnasium
spaces and converts. Units are SI (m, rad, s, N, N·m); poses are 7 numbers
``[x, y, z, qx, qy, qz, qw]`` (world ← tcp, unit quaternion scalar last); six-vectors are
``[x, y, z, rx, ry, rz]``. See python/README.md for the observation and action layouts.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import _hire
from ._hire import HireError, Manifold, qp_config, run_expert_episode

__all__ = [
    "CONTROL_DT",
    "HireError",
    "HireEnv",
    "ExpertPolicy",
    "Manifold",
    "TASKS",
    "expert",
    "load_dataset",
    "make",
    "project",
    "qp_config",
    "record_dataset",
    "run_expert_episode",
]

__version__ = _hire.__version__

#: The task names.
TASKS = ("latch", "connector", "transparent")
#: Seconds per ``step``: the executor's 50 Hz rate.
CONTROL_DT = _hire.CONTROL_DT

_F64 = np.float64
_INF = np.inf


def _box(shape, low=-_INF, high=_INF, dtype=_F64):
    return spaces.Box(low=low, high=high, shape=shape, dtype=dtype)


class HireEnv(gym.Env):
    """One hire-sim task as a Gymnasium environment (build it with :func:`make`).

    ``step(action)`` executes the motion–force command the simulated arm runs (Flexiv's
    ``SendCartesianMotionForce`` fields) for :data:`CONTROL_DT` = 20 ms (20 physics steps of
    1 ms), clamped to the task's limits; a non-finite command is a hold. The reward is the
    number of task stages completed in the step; an episode terminates when every stage is
    done or the task fails (e.g. overload above 15 N), and is truncated at the horizon.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1.0 / CONTROL_DT))}

    def __init__(
        self,
        task: str,
        render_mode: str | None = None,
        images: bool = True,
        overlay_file: str | None = None,
        **overlay: Any,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r}: supported modes are {self.metadata['render_modes']}"
            )
        self._core = _hire.SimEnv(task, overlay or None, overlay_file, images)
        self.task = task
        self.render_mode = render_mode
        self.stage_names = list(self._core.stage_names)
        self.instruction = self._core.instruction
        self.limits = self._core.limits_dict
        self.control_dt = self._core.control_dt
        self.observation_space = self._observation_space()
        self.action_space = self._action_space()

    def _observation_space(self) -> spaces.Dict:
        c = self._core
        h, w, ch = c.image_shape
        img_low = np.zeros((h, w, ch), dtype=np.float32)
        img_high = np.empty((h, w, ch), dtype=np.float32)
        img_high[..., 0] = np.inf  # depth (m); `camera_far` on a miss
        img_high[..., 1] = 1.0  # intensity
        img_low[..., 0] = -np.inf  # transparent depth carries a refraction error
        d: dict[str, spaces.Space] = {}
        for v in c.views:
            d[v] = spaces.Box(low=img_low, high=img_high, dtype=np.float32)
        k, n = c.samples_per_step, c.history_bins
        quat = np.array([-_INF] * 3 + [-1.0] * 4), np.array([_INF] * 3 + [1.0] * 4)
        d.update(
            tcp_pose=spaces.Box(low=quat[0], high=quat[1], dtype=_F64),
            tcp_twist=_box((6,)),
            gripper=_box((1,), 0.0, 1.0),
            wrench=_box((k, 6)),
            wrench_t_rel=_box((k,), -_INF, 0.0),
            wrench_valid=spaces.MultiBinary(k),
            history_wrench=_box((n, 6)),
            history_t_rel=_box((n,), -_INF, 0.0),
            history_valid=spaces.MultiBinary(n),
        )
        return spaces.Dict(d)

    def _action_space(self) -> spaces.Dict:
        lim = self.limits
        home = np.asarray(self._core.home)
        lo = np.concatenate([home[:3] - 0.5, -np.ones(4)])
        hi = np.concatenate([home[:3] + 0.5, np.ones(4)])
        frame_lo = np.concatenate([np.full(3, -10.0), -np.ones(4)])
        frame_hi = np.concatenate([np.full(3, 10.0), np.ones(4)])
        tw = np.asarray(lim["max_twist"])
        wr = np.asarray(lim["max_wrench"])
        vel = np.array([tw[:3].min(), tw[3:].min()])
        acc = np.asarray(lim["max_acc"])
        return spaces.Dict(
            pose_target=spaces.Box(lo, hi, dtype=_F64),
            twist_target=spaces.Box(-tw, tw, dtype=_F64),
            wrench_target=spaces.Box(-wr, wr, dtype=_F64),
            force_axes=spaces.MultiBinary(6),
            force_frame=spaces.Box(frame_lo, frame_hi, dtype=_F64),
            max_vel=spaces.Box(np.zeros(2), vel, dtype=_F64),
            max_acc=spaces.Box(np.zeros(2), acc, dtype=_F64),
            gripper=spaces.Box(0.0, 1.0, shape=(1,), dtype=_F64),
            hold=spaces.Discrete(2),
        )

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(0, 2**63 - 1))
        obs, info = self._core.reset(int(seed) % 2**64)
        return obs, info

    def step(self, action):
        if not isinstance(action, dict):
            action = dict(action)
        return self._core.step(action)

    def hold_action(self) -> dict:
        """The "do nothing" action: a safe hold at the current TCP pose."""
        return self._core.hold_action()

    def render(self):
        """Both views side by side as an RGB ``uint8`` array: shaded intensity tinted by
        depth (near = warm), each 48 × 48 view scaled 4×."""
        if self.render_mode != "rgb_array":
            return None
        views = self._core.render_views()
        far = self._core.camera_far
        tiles = []
        for name in ("global", "wrist"):
            img = views[name]
            depth = np.clip(img[..., 0] / far, 0.0, 1.0)
            inten = np.clip(img[..., 1], 0.0, 1.0)
            rgb = np.stack([inten * (1.0 - 0.5 * depth), inten * 0.9, inten * (0.5 + 0.5 * depth)], -1)
            tiles.append(np.kron(rgb, np.ones((4, 4, 1))))
        return (np.concatenate(tiles, axis=1) * 255.0).astype(np.uint8)

    @property
    def time(self) -> float:
        """Simulated time of the episode (s)."""
        return self._core.time

    def steps_per_second_rust(self, n: int = 200, seed: int = 0) -> float:
        """Steps per second of this env stepped entirely in Rust (hold actions, observations
        built but not converted): the reference for the Python API's overhead."""
        return n / self._core.bench_steps(n, seed)


for _task in TASKS:
    # gymnasium.make("hire/Latch-v0", ...) etc., with Gymnasium's wrappers.
    gym.register(
        id=f"hire/{_task.capitalize()}-v0",
        entry_point="hire:HireEnv",
        kwargs={"task": _task},
        max_episode_steps=None,
    )


def make(task: str, **kwargs: Any) -> HireEnv:
    """``make(task, render_mode=None, images=True, overlay_file=None, **overlay)``.

    ``task`` is ``"latch"``, ``"connector"`` or ``"transparent"``. Every other keyword is a
    key of the task's sim-overlay table (docs/tasks.md#sim-overlays), a number or a range
    ``[lo, hi]`` drawn per episode, e.g. ``make("latch", pivot_x=[0.015, 0.025])``; an unknown
    key or a value outside its limits raises :class:`HireError` naming the key.
    ``images=False`` leaves the camera views out of the observations (faster).
    """
    return HireEnv(task, **kwargs)


class ExpertPolicy:
    """hire-sim's scripted expert for an env's task, as a policy: ``act(obs)`` returns the
    env's action for the next step. It reads the env's episode (including the privileged
    truth the scripted experts use), so it must act on the env it was built for."""

    def __init__(self, env: HireEnv, **settings: Any):
        env = getattr(env, "unwrapped", env)
        if not isinstance(env, HireEnv):
            raise TypeError(f"hire.expert needs a hire environment, got {type(env).__name__}")
        self.env = env
        self._core = _hire.Expert(env._core, **settings)

    def act(self, obs=None) -> dict:
        """The expert's action for the env's next step (``obs`` is accepted for the policy
        interface; the expert reads the env)."""
        return self._core.act(self.env._core)

    __call__ = act

    @property
    def finished(self) -> bool:
        """Whether the script has nothing left to do."""
        return self._core.finished

    def labels(self) -> dict:
        """The expert's labels of the last ``act``: ``authority``, the target ``chunk``
        (reasoner) and the ``hybrid`` command."""
        return self._core.labels()


def expert(env: HireEnv, **settings: Any) -> ExpertPolicy:
    """The scripted expert of ``env``'s task as a policy (``act(obs) -> action``). Settings
    are hire-sim's ``ExpertConfig`` keys: ``noise``, ``recovery_prob``, ``fault``,
    ``approach_offset_prob`` (defaults as in hire-bench's demonstrations)."""
    return ExpertPolicy(env, **settings)


def project(command: dict, manifold: Manifold, limits: dict | None = None,
            prev: dict | None = None, dt: float = CONTROL_DT, measured=None) -> dict:
    """The IME's projection: the feasible command closest to ``command`` (``rho``,
    ``delta_perp``, ``w_ref``, ``s`` in ``manifold``'s chart and task frame) under the
    manifold's constraints and ``limits`` (hire_core::Limits fields; missing ones default),
    moving on from ``prev`` over ``dt`` seconds. ``measured`` is the measured TCP pose
    ``[x, y, z, qx, qy, qz, qw]`` (world): on a monotone manifold ρ may fall back to its chart
    ρ, never below it (without it, never below ``prev``). The result has ``fell_back`` too."""
    return _hire.project(command, manifold, limits, prev, dt, measured)


def load_dataset(path) -> list[dict]:
    """Episodes of a hire-sim dataset directory (``manifest.json`` + episode files) as dicts of
    NumPy arrays (python/README.md lists the keys)."""
    return _hire.load_dataset(str(path))


def record_dataset(path, task: str, episodes: int = 10, seed: int = 0, images: bool = True,
                   threads: int = 1, overlay_file: str | None = None,
                   overlay: dict | None = None, **expert_settings: Any) -> dict:
    """Record expert demonstrations with hire-sim's own generator (the format hire-bench
    trains on) into ``path``; returns ``{stage: (successes, episodes)}``."""
    return _hire.record_dataset(str(path), task, episodes, seed, images, threads, overlay,
                                overlay_file, **expert_settings)
