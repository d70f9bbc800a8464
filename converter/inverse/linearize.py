"""The affine map from controls to next-step marker velocities (thesis eq. 2.11), from MuJoCo itself.

Notation (SI): ``a`` are the QP's controls (muscle or exciter-group activations, in [0, 1]); the
actuator controls are ``ctrl = clip(E a, 0, 1)`` with the (nu, nc) control matrix ``E`` of a
:class:`~converter.inverse.controls.ControlMap`. The *next-step marker velocity* is

    v_{i+1}(a) = J(q_i) qvel_{i+1}(a)          (3 nm,) in m/s

with ``J`` the site Jacobians at the current configuration, so the marker positions after the step
are x_{i+1} = x_i + h v_{i+1} to first order (exactly for sites on flex vertex bodies, which move on
world-axis slides). The map is written as ``v(a) = v0 + H (a - a0)`` around a linearisation point
``a0`` (:class:`AffineMap`).

How ``H`` is obtained: :class:`FiniteDifferenceLinearizer`
-----------------------------------------------------------
The real MuJoCo step is split as ``mj_step1`` (positions, velocities: independent of ctrl) once,
then for the base point and each control column a copy of the data runs ``mj_step2`` (actuation,
the discrete implicit solve with constraints, integration) with ``ctrl = E (a0 + delta e_j)``:
``H[:, j] = J (qvel_next(a0 + delta e_j) - qvel_next(a0)) / delta`` (a secant; ``delta`` is moved to
the other side of ``a0_j`` where ``a0_j + delta > 1`` so no control is clamped). This costs one
``mj_step1`` plus (nc + 1) ``mj_step2`` per inverse step, and the same step is then finished with
the chosen ``a`` (so the derivative work includes the real step's ``mj_step2`` for the base point).

Accuracy (measured with mujoco 4.0.1; ``tests/inverse/test_linearize.py``):

* Fixed-gain actuators (the constant-force tongue fibres): ``qvel_next`` is affine in ctrl up to
  the solver tolerance, so the secant is exact for any ``a`` (not only near ``a0``).
* Peck muscles (``gaintype="muscle"``): under ``integrator="discrete"`` MuJoCo folds the muscle's
  length stiffness u * dF/dl (clamped to its stabilising sign, i.e. on the rising half of the FL
  curve) into the implicit metric, so qvel_next is a *rational* function of u (6-11 % nonlinear
  over u 0 -> 1). The secant is then exact only at ``a0`` and ``a0 + delta e_j``; the tracker
  re-linearises every step around the previous activations (and optionally once more around the QP
  solution, ``relinearize=1``), which makes the error second order in the per-step change of ``a``.
  Measured on jaw_hyoid (14 bilateral Peck controls, tangent at a0): the error of the predicted
  change relative to the change is 0.33 / 0.034 / 0.0032 for |a - a0| = 0.1 / 0.01 / 0.001.
* Contacts and joint limits (bite stops, the posterior TMJ wall) make the map piecewise affine: a
  step whose contact set differs from the one at ``a0`` is mispredicted (seen while the jaw settles
  on the bite stops in the first 0.1 s of the /a/ run, up to 0.03 m/s). A larger secant step
  (``fd_delta = 0.05``) spans such switches better than the tangent.

Cost on jaw_hyoid_tongue (nv 2502, nu 1596) on the shared 2-core box: mj_step1 ~7-10 ms, each
column ~18-35 ms (``mj_copyData`` 0.8 ms + ``mj_step2``), i.e. 0.5-1.4 s for 23 columns.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import mujoco
import numpy as np

from converter.inverse.controls import ControlMap


@dataclass
class AffineMap:
    """v(a) = v0 + H (a - a0): next-step marker velocities (3 nm,) in m/s for controls a (nc,)."""

    a0: np.ndarray
    v0: np.ndarray
    H: np.ndarray
    qvel0: np.ndarray | None = None  # next-step joint velocities at a0 (nv,)
    B: np.ndarray | None = None  # d qvel_next / d a (nv, nc)

    def predict(self, a: np.ndarray) -> np.ndarray:
        """Predicted next-step marker velocities (m/s) for controls ``a``."""
        return self.v0 + self.H @ (np.asarray(a, float) - self.a0)

    def predict_qvel(self, a: np.ndarray) -> np.ndarray:
        """Predicted next-step joint velocities for controls ``a`` (needs ``B``)."""
        if self.B is None or self.qvel0 is None:
            raise ValueError("this map was built without joint-space columns")
        return self.qvel0 + self.B @ (np.asarray(a, float) - self.a0)


def site_jacobian(model: mujoco.MjModel, data: mujoco.MjData, site_ids: np.ndarray) -> np.ndarray:
    """(3 nm, nv) translational Jacobians of the sites at the data's current kinematics."""
    J = np.zeros((3 * len(site_ids), model.nv))
    for k, s in enumerate(site_ids):
        mujoco.mj_jacSite(model, data, J[3 * k: 3 * k + 3], None, int(s))
    return J


@dataclass
class LinearizeTiming:
    """Wall-clock seconds spent in the last :meth:`FiniteDifferenceLinearizer.linearize` call."""

    step1_s: float = 0.0
    columns_s: float = 0.0
    n_columns: int = 0


@dataclass
class FiniteDifferenceLinearizer:
    """Secant finite differences of the real MuJoCo step along each control column (module docstring).

    Args:
        model: the compiled model.
        site_ids: the marker sites, in order.
        controls: the control map (``E``).
        delta: secant step in activation units (the map is affine for fixed-gain actuators, so any
            value works there; for Peck muscles a small one, 1e-3 to 1e-2, gives the tangent).
        threads: worker threads for the columns (MuJoCo releases the GIL inside ``mj_step2``).
    """

    model: mujoco.MjModel
    site_ids: np.ndarray
    controls: ControlMap
    delta: float = 1e-3
    threads: int = 1
    timing: LinearizeTiming = field(default_factory=LinearizeTiming)
    last_jacobian: np.ndarray | None = field(default=None, init=False, repr=False)
    _scratch: list = field(default_factory=list, init=False, repr=False)
    _pool: ThreadPoolExecutor | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        if not 0 < self.delta <= 0.5:
            raise ValueError(f"delta {self.delta} must be in (0, 0.5]")
        self.site_ids = np.asarray(self.site_ids, int)
        n = max(1, int(self.threads))
        self._scratch = [mujoco.MjData(self.model) for _ in range(n)]
        if n > 1:
            self._pool = ThreadPoolExecutor(max_workers=n)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def _next_qvel(self, scratch: mujoco.MjData, data: mujoco.MjData, a: np.ndarray) -> np.ndarray:
        mujoco.mj_copyData(scratch, self.model, data)
        scratch.ctrl[:] = self.controls.ctrl(a)
        mujoco.mj_step2(self.model, scratch)
        return scratch.qvel.copy()

    def linearize(self, data: mujoco.MjData, a0: np.ndarray, *, step1_done: bool = False) -> AffineMap:
        """The affine map around ``a0`` at the state of ``data``.

        ``data`` must be at the start of a step. Unless ``step1_done``, ``mj_step1`` is run on it (so
        its kinematics, site positions and Jacobians are those of the current state and the caller
        finishes the step with ``mj_step2``). ``data`` is not advanced.
        """
        m = self.model
        a0 = np.clip(np.asarray(a0, float), 0.0, 1.0)
        t0 = time.perf_counter()
        if not step1_done:
            mujoco.mj_step1(m, data)
        J = site_jacobian(m, data, self.site_ids)
        self.last_jacobian = J
        t1 = time.perf_counter()
        nc = self.controls.n
        steps = np.where(a0 + self.delta <= 1.0, self.delta, -self.delta)
        points = [a0] + [a0 + steps[j] * np.eye(nc)[j] for j in range(nc)]
        if self._pool is None:
            q = [self._next_qvel(self._scratch[0], data, p) for p in points]
        else:
            n = len(self._scratch)
            chunks = [list(range(k, len(points), n)) for k in range(n)]

            def run(k: int) -> list[tuple[int, np.ndarray]]:
                return [(i, self._next_qvel(self._scratch[k], data, points[i])) for i in chunks[k]]

            q = [None] * len(points)
            for part in self._pool.map(run, range(n)):
                for i, v in part:
                    q[i] = v
        qvel0 = q[0]
        B = np.column_stack([(q[j + 1] - qvel0) / steps[j] for j in range(nc)]) if nc else np.zeros((m.nv, 0))
        self.timing = LinearizeTiming(t1 - t0, time.perf_counter() - t1, len(points))
        return AffineMap(a0=a0, v0=J @ qvel0, H=J @ B, qvel0=qvel0, B=B)
