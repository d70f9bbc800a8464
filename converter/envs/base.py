"""The base task: muscle-activation actions, marker observations, a tolerance-shaped marker reward.

Observations (an ``OrderedDict`` of float arrays; SI units):

* ``time`` (1,): s since the episode start;
* ``markers`` (M, 3): tracked marker positions, m (world frame);
* ``targets`` (M, 3): their targets now; ``next_targets`` (M, 3): one control step ahead;
* ``jaw_pose`` (J,): jaw joint positions (model.json ``joints["jaw"]``: protrusion m, depression m,
  hinge rad); empty for a model without a jaw;
* ``muscle_length`` (K,): per model.json muscle, summed actuator length over its rest value
  (dimensionless, 1 at the model's reference pose ``qpos0``);
* ``muscle_velocity`` (K,): the same sum's rate over the rest value, 1/s.

Reward: ``rewards.tolerance(e, bounds=(0, reward_bound), margin=reward_margin, sigmoid="gaussian")`` of
the mean marker distance ``e`` (m; weighted by the task's ``marker_weights``, default 1), in [0, 1].
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

import mujoco
import numpy as np
from dm_control.suite import base
from dm_control.utils import rewards

from converter.envs.actions import ActionMap, build_action_map
from converter.envs.model_info import ModelInfo
from converter.errors import InputError


@dataclass(frozen=True)
class RewardShape:
    """``rewards.tolerance`` parameters for the mean marker error (m)."""

    bound: float = 5e-4      # error <= bound gives reward 1 (m)
    margin: float = 5e-3     # distance beyond the bound where the reward falls to value_at_margin (m)
    value_at_margin: float = 0.1
    sigmoid: str = "gaussian"

    def __call__(self, error: float) -> float:
        return float(rewards.tolerance(error, bounds=(0.0, self.bound), margin=self.margin,
                                       sigmoid=self.sigmoid, value_at_margin=self.value_at_margin))


class FrankTask(base.Task):
    """Common machinery of the frankmj tasks; subclasses give markers, targets and a time limit.

    Args:
      info: the model folder's lookups (see :class:`ModelInfo`).
      markers: tracked marker names (model.json markers, ``tongue:<node>`` or site names).
      controls: ``"muscles"`` (one action per muscle) or ``"exciters"`` (one per exciter group).
      bilateral: drive left and right together (one action per pair).
      groups: exciter/muscle names of the actions for ``controls="exciters"`` (default: §5.2.1 list).
      reward_bound, reward_margin: reward shape (m), see :class:`RewardShape`.
      settle: seconds of zero activation simulated once (and cached) before every episode: the
        episode starts from that settled state at time 0. 0 starts from the model's ``qpos0``.
      random: seed or ``numpy.random.RandomState`` (dm_control convention).
    """

    #: Default episode length (s); ``load`` uses it unless ``environment_kwargs["time_limit"]`` is given.
    default_time_limit: float = 0.4

    def __init__(self, info: ModelInfo, markers: list[str] | tuple[str, ...], *, controls: str = "muscles",
                 bilateral: bool = False, groups: list[str] | None = None, reward_bound: float = 5e-4,
                 reward_margin: float = 5e-3, settle: float = 0.0, random=None) -> None:
        super().__init__(random=random)
        if not markers:
            raise InputError(f"{info.folder}: the task has no markers to track")
        if settle < 0:
            raise InputError(f"settle must be >= 0 s, not {settle}")
        self.info = info
        self.action_map: ActionMap = build_action_map(info, controls, bilateral, groups)
        self.marker_names: tuple[str, ...] = tuple(markers)
        self.marker_site_ids = info.site_ids(self.marker_names)
        self.marker_weights = np.ones(len(self.marker_names))
        self.reward_shape = RewardShape(reward_bound, reward_margin)
        self.settle = float(settle)
        self.control_timestep = float(info.model.opt.timestep)  # set by converter.envs.load
        self.episode_steps = int(round(self.default_time_limit / self.control_timestep))  # set by load
        self._muscles = info.muscle_matrix()
        self._jaw_adr = info.joint_qpos_adr("jaw")
        self._rest_length = self._reference_muscle_length(info.model)
        self._initial_state: np.ndarray | None = None

    # -- subclass API ------------------------------------------------------------------------------
    def target_positions(self, t: float) -> np.ndarray:
        """(M, 3) target marker positions (m) at episode time ``t`` (s)."""
        raise NotImplementedError

    def initialize_state(self, physics) -> None:
        """Hook for tasks that randomise the initial state (called after the settled state is set)."""

    # -- helpers -----------------------------------------------------------------------------------
    def reseed(self, seed: int | None) -> None:
        """Replace the task's random state (rollouts seed each episode: ``seed + episode``)."""
        self._random = np.random.RandomState(seed)

    def _reference_muscle_length(self, m: mujoco.MjModel) -> np.ndarray:
        d = mujoco.MjData(m)
        mujoco.mj_fwdPosition(m, d)
        rest = self._muscles @ d.actuator_length
        return np.where(rest > 0, rest, 1.0)

    def _state_spec(self) -> int:
        return int(mujoco.mjtState.mjSTATE_PHYSICS)

    def _settled_state(self, physics) -> np.ndarray:
        m, d = physics.model.ptr, physics.data.ptr
        if self._initial_state is None:
            d.ctrl[:] = 0.0
            if self.settle > 0:
                mujoco.mj_step(m, d, int(round(self.settle / m.opt.timestep)))
            state = np.empty(mujoco.mj_stateSize(m, self._state_spec()))
            mujoco.mj_getState(m, d, state, self._state_spec())
            self._initial_state = state
        return self._initial_state

    def marker_positions(self, physics) -> np.ndarray:
        return physics.data.site_xpos[self.marker_site_ids].copy()

    def marker_errors(self, physics) -> np.ndarray:
        """(M,) distance (m) of each marker from its target now."""
        return np.linalg.norm(self.marker_positions(physics) - self.target_positions(physics.data.time), axis=1)

    def marker_error(self, physics) -> float:
        """Mean marker distance (m) from the targets now (weighted by ``marker_weights``)."""
        return float(np.average(self.marker_errors(physics), weights=self.marker_weights))

    # -- dm_control Task API -----------------------------------------------------------------------
    def action_spec(self, physics):
        return self.action_map.spec()

    def initialize_episode(self, physics) -> None:
        m, d = physics.model.ptr, physics.data.ptr
        state = self._settled_state(physics)
        mujoco.mj_setState(m, d, state, self._state_spec())
        d.time = 0.0
        d.ctrl[:] = 0.0
        self.initialize_state(physics)
        d.time = 0.0
        super().initialize_episode(physics)

    def before_step(self, action, physics) -> None:
        physics.data.ctrl[:] = self.action_map.controls(action)

    def get_observation(self, physics) -> collections.OrderedDict:
        d = physics.data
        t = float(d.time)
        obs = collections.OrderedDict()
        obs["time"] = np.array([t])
        obs["markers"] = self.marker_positions(physics)
        obs["targets"] = self.target_positions(t)
        obs["next_targets"] = self.target_positions(t + self.control_timestep)
        obs["jaw_pose"] = d.qpos[self._jaw_adr].copy()
        obs["muscle_length"] = (self._muscles @ d.actuator_length) / self._rest_length
        obs["muscle_velocity"] = (self._muscles @ d.actuator_velocity) / self._rest_length
        return obs

    def get_reward(self, physics) -> float:
        return self.reward_shape(self.marker_error(physics))

    def get_termination(self, physics):
        """Ends the episode (discount 0) if the state is no longer finite; else the time limit decides."""
        if not (np.isfinite(physics.data.qpos).all() and np.isfinite(physics.data.qvel).all()):
            return 0.0
        return None
