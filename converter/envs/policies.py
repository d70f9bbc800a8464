"""Policies for rollouts: ``reset(env)`` at the start of an episode, then ``policy(time_step) -> action``.

* :class:`ZeroPolicy`: all activations 0 (gravity and passive tissue only).
* :class:`RandomPolicy`: uniform activations in [0, ``scale``], seeded from the task's random state.
* :class:`OpenLoopPolicy`: replays an action file (``.npz``: ``time`` (T,) s, ``actions`` (T, A), optional
  ``action_names`` (A,)); action k is applied from ``time[k]`` until ``time[k+1]`` (the last one is held).
  The ``episode_*.npz`` files ``frankmj rollout`` writes are valid action files.
* :class:`InversePolicy`: the per-step tracking QP of ``converter.inverse`` (issue 6), driving the
  task's markers towards their targets one step ahead.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from converter.errors import InputError

POLICIES = ("zero", "random", "open-loop", "inverse")


@runtime_checkable
class Policy(Protocol):
    """What :func:`converter.envs.rollout.run_episode` drives an environment with."""

    def reset(self, env) -> None:
        """Called after ``env.reset()`` at the start of each episode."""

    def __call__(self, time_step) -> np.ndarray:
        """The action (A,) for the step after ``time_step``."""


class ZeroPolicy:
    """All activations zero."""

    def reset(self, env) -> None:
        self._zeros = np.zeros(env.action_spec().shape)

    def __call__(self, time_step) -> np.ndarray:
        return self._zeros


class RandomPolicy:
    """Independent uniform activations in [0, ``scale``] each step (seeded by the task's random state)."""

    def __init__(self, scale: float = 1.0) -> None:
        self.scale = float(scale)

    def reset(self, env) -> None:
        self._shape = env.action_spec().shape
        self._rng = np.random.RandomState(env.task.random.randint(2**31 - 1))

    def __call__(self, time_step) -> np.ndarray:
        return self._rng.uniform(0.0, self.scale, self._shape)


class OpenLoopPolicy:
    """Replay actions from a file, zero-order hold in time."""

    def __init__(self, path: str | Path) -> None:
        path = Path(path)
        if not path.is_file():
            raise InputError(f"{path}: open-loop action file not found")
        try:
            with np.load(path, allow_pickle=False) as z:
                if "actions" not in z.files or "time" not in z.files:
                    raise InputError(f"{path}: an open-loop file needs arrays time (T,) and actions (T, A)")
                self.time = np.asarray(z["time"], float)
                self.actions = np.asarray(z["actions"], float)
                self.names = tuple(str(n) for n in z["action_names"]) if "action_names" in z.files else None
        except (OSError, ValueError) as exc:
            raise InputError(f"{path}: not a .npz action file ({exc})") from None
        self.time = self.time[: len(self.actions)]  # rollout files store one more observation time than actions
        if self.actions.ndim != 2 or len(self.time) != len(self.actions) or len(self.time) == 0:
            raise InputError(f"{path}: time {self.time.shape} and actions {self.actions.shape} do not match")
        if not (np.isfinite(self.actions).all() and (np.diff(self.time) > 0).all()):
            raise InputError(f"{path}: actions must be finite and time strictly increasing")
        self.path = path

    def reset(self, env) -> None:
        names = env.task.action_map.names
        if self.actions.shape[1] != len(names):
            raise InputError(f"{self.path}: {self.actions.shape[1]} actions per step, the environment has {len(names)}")
        if self.names is not None and self.names != tuple(names):
            raise InputError(f"{self.path}: action names {self.names[:4]}... differ from the environment's "
                             f"{tuple(names)[:4]}... (same controls/bilateral options?)")
        self._data = env.physics.data

    def __call__(self, time_step) -> np.ndarray:
        t = float(self._data.time)  # (not the observation: it may be flattened)
        k = max(int(np.searchsorted(self.time, t + 1e-9, side="right")) - 1, 0)
        return self.actions[k]


class InversePolicy:
    """The per-step tracking QP of ``converter.inverse`` (Tang 2017, eq. 2.11) as a policy.

    Each control step it linearises the real MuJoCo step around the previous action (the
    linearizer ``config.derivative`` names: analytic by default, see
    :func:`converter.inverse.linearize.make_linearizer`), builds the QP of :func:`converter.inverse.tracker.build_qp` for the
    target velocity ``v* = (x*(t+h) - x*(t)) / h + beta (x*(t) - x(t)) / h`` of the task's markers
    (weighted by ``marker_weights``) and solves it in the action space (actions are the QP's
    controls: the environment's gain matrix is the control matrix E). Needs ``n_sub_steps = 1``.

    Args: a :class:`converter.inverse.tracker.TrackingConfig` or its fields as keywords
    (``wm``, ``wa``, ``wd``, ``position_gain``, ``velocity_scale``, ``solver``, ``relinearize``, ...).
    """

    def __init__(self, config=None, **overrides) -> None:
        try:
            from converter.inverse.tracker import TrackingConfig
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.startswith("converter.inverse"):
                raise InputError("the inverse policy needs converter.inverse (issue 6: inverse tracking), "
                                 "which this build does not have") from None
            raise
        import dataclasses

        try:
            cfg = dataclasses.replace(config or TrackingConfig(), **overrides)
        except TypeError as exc:
            raise InputError(f"inverse policy: {exc}") from None
        cfg.validate()
        self.config = cfg
        self.qp_failures = 0
        self._lin = None

    def reset(self, env) -> None:
        from converter.inverse.controls import ControlMap
        from converter.inverse.linearize import make_linearizer

        task, physics = env.task, env.physics
        if abs(env.control_timestep() - physics.timestep()) > 1e-12:
            raise InputError("the inverse policy linearises one physics step: use n_sub_steps = 1")
        if self._lin is not None:
            self._lin.close()
        names = list(task.action_map.names)
        self._controls = ControlMap(names, task.action_map.gains, [[] for _ in names], [])
        self._task, self._data, self._h = task, physics.data.ptr, float(physics.timestep())
        self._sites = np.asarray(task.marker_site_ids, int)
        self._lin = make_linearizer(physics.model.ptr, self._sites, self._controls, self.config)
        self._rows = np.repeat(np.asarray(task.marker_weights, float), 3)
        self._a = np.zeros(len(names))

    def __call__(self, time_step) -> np.ndarray:
        from converter.inverse.tracker import build_qp, solve_box_qp

        cfg, d, h = self.config, self._data, self._h
        t0 = float(d.time)
        if t0 + h <= cfg.track_from + 1e-9:
            self._a = np.zeros_like(self._a)
            return self._a
        lin = self._lin.linearize(d, self._a)  # mj_step1 on the env's data; the env's step then runs mj_step2
        x = d.site_xpos[self._sites]
        xs0, xs1 = self._task.target_positions(t0), self._task.target_positions(t0 + h)
        v_star = ((xs1 - xs0) / h + cfg.position_gain * (xs0 - x) / h).ravel()
        a = self._a
        for it in range(cfg.relinearize + 1):
            if it > 0:
                lin = self._lin.linearize(d, a, step1_done=True)
            qp = build_qp(lin, v_star, self._a, self._rows, cfg, h)
            sol = solve_box_qp(qp.P, qp.q, cfg.solver, a)
            if sol is None:
                self.qp_failures += 1
                sol = a
            a = sol
        self._a = np.asarray(a, float)
        return self._a


def make_policy(kind: str, file: str | Path | None = None, **kwargs) -> Policy:
    """A policy by name: ``zero``, ``random``, ``open-loop`` (needs ``file``) or ``inverse``."""
    if kind in ("zero", "open-loop") and kwargs:
        raise InputError(f"the {kind} policy takes no options (got {sorted(kwargs)})")
    if kind == "zero":
        return ZeroPolicy()
    if kind == "random":
        try:
            return RandomPolicy(**kwargs)
        except TypeError as exc:
            raise InputError(f"random policy: {exc}") from None
    if kind == "open-loop":
        if file is None:
            raise InputError("the open-loop policy needs an action file (--policy open-loop FILE)")
        return OpenLoopPolicy(file)
    if kind == "inverse":
        return InversePolicy(**kwargs)
    raise InputError(f"unknown policy {kind!r}; policies: {', '.join(POLICIES)}")
