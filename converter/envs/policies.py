"""Policies for rollouts: ``reset(env)`` at the start of an episode, then ``policy(time_step) -> action``.

* :class:`ZeroPolicy`: all activations 0 (gravity and passive tissue only).
* :class:`RandomPolicy`: uniform activations in [0, ``scale``], seeded from the task's random state.
* :class:`OpenLoopPolicy`: replays an action file (``.npz``: ``time`` (T,) s, ``actions`` (T, A), optional
  ``action_names`` (A,)); action k is applied from ``time[k]`` until ``time[k+1]`` (the last one is held).
  The ``episode_*.npz`` files ``frankmj rollout`` writes are valid action files.
* :class:`InversePolicy`: the per-step QP tracker of ``converter.inverse`` (issue 6), driving
  actuator controls towards the task's ``next_targets``; it needs that module.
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

    def __call__(self, time_step) -> np.ndarray:
        t = float(time_step.observation["time"][0])
        k = max(int(np.searchsorted(self.time, t + 1e-9, side="right")) - 1, 0)
        return self.actions[k]


class InversePolicy:
    """Adapter for the per-step QP tracker of ``converter.inverse`` (issue 6).

    Each step it asks the tracker for the actions that bring the task's markers to ``next_targets``.
    """

    def __init__(self, **tracker_kwargs) -> None:
        try:
            from converter import inverse  # noqa: F401
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.startswith("converter.inverse") or exc.name == "converter.inverse":
                raise InputError("the inverse policy needs converter.inverse (issue 6: inverse tracking), "
                                 "which this build does not have yet") from None
            raise
        self._inverse = inverse
        self._kwargs = tracker_kwargs
        raise InputError("converter.inverse is present but this adapter has not been wired to its API yet")

    def reset(self, env) -> None:  # pragma: no cover - see __init__
        raise NotImplementedError

    def __call__(self, time_step) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError


def make_policy(kind: str, file: str | Path | None = None, **kwargs) -> Policy:
    """A policy by name: ``zero``, ``random``, ``open-loop`` (needs ``file``) or ``inverse``."""
    if kind == "zero":
        return ZeroPolicy()
    if kind == "random":
        return RandomPolicy(**kwargs)
    if kind == "open-loop":
        if file is None:
            raise InputError("the open-loop policy needs an action file (--policy open-loop FILE)")
        return OpenLoopPolicy(file)
    if kind == "inverse":
        return InversePolicy(**kwargs)
    raise InputError(f"unknown policy {kind!r}; policies: {', '.join(POLICIES)}")
