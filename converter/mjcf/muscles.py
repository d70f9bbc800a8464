"""Muscle actuators for the MJCF writer: Peck muscles and constant-force fibres on spatial tendons.

Every muscle (or fibre segment) is a MuJoCo **spatial tendon** through sites that the caller has
already created (on bones or on flex vertex bodies), plus one **actuator on that tendon** with
``dyntype="none"``, ``ctrlrange="0 1"``, ``ctrllimited="true"`` and gear 1. The tendon and the
actuator share the muscle's name (MuJoCo names are per object type).

Sign convention
---------------
MuJoCo's scalar actuator/tendon force is positive when it *lengthens* the tendon, so a pulling
muscle has ``actuator_force < 0``. :func:`peck_force` returns the physiological **tension**
``T = -F`` (positive = pulling). A positive control always shortens the tendon.

Force model (SI; l tendon length, v = dl/dt, u = ctrl in [0, 1])
----------------------------------------------------------------
Peck (thesis eqs. 2.5-2.6, ArtiSynth ``PeckAxialMuscle``), with
ln = (l - lopt r) / (lopt (1 - r)), ``r`` the tendon ratio::

    T(l, v, u) = Fmax [u FL(ln) + FP(l)] + d v
    FL = 1/2 (1 + cos 2 pi ln)  for 0.5 < ln < 1.5, else 0
    FP = pf (l - lopt)/(lmax - lopt) on (lopt, lmax), pf for l >= lmax, 0 below lopt

Where each part lives in the MuJoCo model:

* **Active term u Fmax FL -> actuator gain.** ``gaintype="muscle"``, ``biastype="none"``. MuJoCo's
  ``mju_muscleGain`` uses L = range[0] + (len - lengthrange[0]) / L0 with
  L0 = (lengthrange[1] - lengthrange[0]) / (range[1] - range[0]). With ``range = [0.5, 1.5]`` and
  ``lengthrange = [lopt r + 0.5 lopt (1 - r), lopt r + 1.5 lopt (1 - r)]`` (set explicitly, see
  :func:`peck_length_range`) L equals ln exactly. The FL curve is MuJoCo's piecewise-quadratic bump
  on [lmin, lmax] (C1, peak 1 at L = 1), not the cosine:

  - ``fl_fit="support"`` (default): lmin = 0.5, lmax = 1.5, force Fmax. Exact at ln = 0.5, 0.75, 1,
    1.25, 1.5, zero outside (0.5, 1.5) like Peck; **max error 0.0280 Fmax** (at ln = 0.675/1.325).
  - ``fl_fit="minimax"``: lmin = 0.49292, lmax = 1.50708, force 0.97954 Fmax; **max error 0.0205
    Fmax** over all ln, but the peak is 0.98 Fmax and the support leaks 0.007 outside (0.5, 1.5).

  The force-velocity factor is made 1: ``fvmax = 1`` gives FV = 1 exactly for lengthening, and
  ``vmax = 1e9`` gives FV = (1 + v/(L0 vmax))^2 = 1 - O(1e-7) for shortening at 1 m/s. (Larger vmax
  is *not* safe: ``spec.to_xml()`` writes an entry of ``gainprm`` as 0 when it is below about 1e-12 of
  the largest entry.) ``fpmax`` must be positive for the compiler but is unused (no muscle bias).
  The compiler's automatic length-range computation skips actuators whose lengthrange is already
  set when ``compiler.lengthrange useexisting="true"`` (the default), which
  :func:`add_peck_muscle` enforces.
* **Passive term Fmax FP -> tendon spring(s), not the actuator.** The muscle tendon gets
  ``stiffness = k = Fmax pf / (lmax - lopt)`` with a dead band ``springlength = [eps, lopt]``: zero
  force for eps <= l <= lopt, -k (l - lopt) above; eps = :data:`SPRING_DEADBAND_LOW` (1 um) is
  below any muscle length, so the spring never pushes. The lower bound is eps, not 0, because MuJoCo
  4.1 turns a spatial tendon with ``springlength = "0 L"`` into a pull-only *cable* whose spring and
  damper merge into one smoothed tension (changelog 4.1.0, breaking change 4): the ramp would no
  longer be Peck's, and the muscle's damping would stop pushing while the tendon shortens. ``"eps L"``
  is the changelog's own migration to the exact piecewise-linear spring.
  ``passive="saturating"`` (default) adds a companion tendon ``<name>_sat`` on the same sites with
  ``stiffness = -k`` and ``springlength = [eps, lmax]``, which cancels the slope beyond lmax, so the sum
  is exactly Peck's ramp-then-constant, pf Fmax for l >= lmax; it is tensile or zero at every length.
  The companion is invisible (alpha 0) and adds one tendon (no actuator) per muscle. ``passive="linear"`` omits it; beyond lmax the spring then
  keeps rising, overshooting Peck by Fmax pf (l - lmax)/(lmax - lopt) (jaw muscles, pf 0.015,
  lmax/lopt 1.28: 0.012 Fmax at ln = 1.5; larynx, pf 0.2, lmax/lopt 1.21, r 0.1: 0.23 Fmax at ln = 1.5).
  Under ``integrator="discrete"`` the negative companion stiffness is clamped out of the implicit
  metric (measured), so beyond lmax the step sees a stiffness h^2 k that the force does not have (an
  extra effective mass h^2 k, 25 % on a 10 g test mass at h = 5 ms, k = 100 N/m); the forces
  themselves are exact under every integrator.
* **Damping d v -> tendon damping** (``damping = d``) on the muscle tendon. As in Peck, it is the
  only term that can push (while the tendon shortens).

Affinity in u: the actuator force is F = g(l, v) u + b with g = -Fmax FL(ln) FV(v) from
``mju_muscleGain`` and b = 0 (no activation dynamics: ``dyntype="none"``, so MuJoCo uses ctrl
directly; ctrl is clamped to [0, 1]; no forcerange). All passive parts are tendon properties that do
not see u. So the total muscle force -T = g u + b_passive(l, v) is exactly affine in u at a given
state; :func:`actuator_force_model` returns (g, b) from the compiled model. The *next-step state*
is affine in u under ``Euler`` (exactly) and ``implicitfast`` (nearly: only the implicit damping of
the FV slope while shortening, 2 u Fmax FL/(L0 vmax), enters; 6e-8 relative in the test model), but
**not under ``discrete``**: there the ascending-limb slope u dF/dl enters
the implicit metric (measured 10 % nonlinearity of qvel over u 0 -> 1 in the tiny test model; the
descending limb is clamped out and stays affine).

Constant-force fibres (tongue line fibres): ``gaintype="fixed"``, ``gainprm[0] = -Fmax``, no bias,
no tendon passive properties: T = Fmax u.

Every number this module writes is rounded to 6 significant digits first, because that is what
``spec.to_xml()`` writes; the compiled spec and the model reloaded from its XML are then identical
in all muscle parameters (site positions the caller sets are written at 6 digits too).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Sequence

import mujoco
import numpy as np

from converter.template.model import PeckLaw

__all__ = [
    "FL_FITS",
    "MUSCLE_VMAX",
    "MuscleHandles",
    "actuator_force_model",
    "add_constant_force_fibre",
    "add_peck_muscle",
    "add_tendon",
    "muscle_fl_curve",
    "peck_force",
    "peck_length_range",
    "tendon_passive_force",
]

FlFit = Literal["support", "minimax"]
PassiveMode = Literal["saturating", "linear"]

FL_RANGE: tuple[float, float] = (0.5, 1.5)
"""MuJoCo muscle ``range``: with the lengthrange of :func:`peck_length_range`, L = ln exactly."""

FL_FITS: dict[str, tuple[float, float, float]] = {
    "support": (1.0, 0.5, 1.5),
    "minimax": (0.97954, 0.49292, 1.50708),
}
"""(force scale, lmin, lmax) of MuJoCo's FL bump for each fit (see the module docstring)."""

MUSCLE_VMAX = 1e9
"""Muscle ``vmax`` (in L0/s) that makes the force-velocity factor 1 to ~1e-7."""

SPRING_DEADBAND_LOW = 1e-6
"""Lower end (m) of the tendon springs' dead band: not 0, which MuJoCo 4.1 reads as a pull-only cable."""

_FPMAX_UNUSED = 1.0  # must be > 0 for the compiler; unused since biastype="none"
_SAT_SUFFIX = "_sat"


def _r6(x: float) -> float:
    """Round to the 6 significant digits that ``spec.to_xml()`` writes."""
    return float(f"{float(x):.6g}")


@dataclass(frozen=True)
class MuscleHandles:
    """Names of what :func:`add_peck_muscle` / :func:`add_constant_force_fibre` created.

    Names, not ``Mjs*`` objects, so they can go into indexes/JSON and stay valid when the spec is
    edited; get the objects with ``spec.tendon(h.tendon)`` / ``spec.actuator(h.actuator)``.
    ``tendon`` and ``actuator`` are both ``name``; ``saturation_tendon`` (``<name>_sat``) exists only
    for Peck muscles with ``passive="saturating"`` and a positive passive fraction.
    """

    name: str
    kind: Literal["peck", "constant"]
    tendon: str
    actuator: str
    saturation_tendon: str | None = None

    @property
    def tendons(self) -> tuple[str, ...]:
        """All tendons of this muscle (the muscle tendon first)."""
        return (self.tendon,) if self.saturation_tendon is None else (self.tendon, self.saturation_tendon)


# ---------------------------------------------------------------------------------------------
# Reference formulas (numpy)


def peck_length_range(law: PeckLaw) -> tuple[float, float]:
    """Tendon lengths (m) at ln = 0.5 and ln = 1.5: the actuator ``lengthrange`` that maps L = ln."""
    lopt, r = law.opt_length, law.tendon_ratio
    fibre = lopt * (1.0 - r)
    return (lopt * r + FL_RANGE[0] * fibre, lopt * r + FL_RANGE[1] * fibre)


def muscle_fl_curve(ln: np.ndarray, fit: FlFit = "support") -> np.ndarray:
    """MuJoCo's muscle FL factor (``mju_muscleGainLength``) times the fit's force scale, at ln.

    This is what the model actually produces (per unit Fmax and u, at zero velocity); compare with
    ``PeckLaw.active``.
    """
    scale, lmin, lmax = FL_FITS[fit]
    x = np.asarray(ln, float)
    a, b = 0.5 * (lmin + 1.0), 0.5 * (1.0 + lmax)
    out = np.zeros_like(x)
    m = (x >= lmin) & (x <= a)
    out[m] = 0.5 * ((x[m] - lmin) / (a - lmin)) ** 2
    m = (x > a) & (x <= 1.0)
    out[m] = 1.0 - 0.5 * ((1.0 - x[m]) / (1.0 - a)) ** 2
    m = (x > 1.0) & (x <= b)
    out[m] = 1.0 - 0.5 * ((x[m] - 1.0) / (b - 1.0)) ** 2
    m = (x > b) & (x <= lmax)
    out[m] = 0.5 * ((lmax - x[m]) / (lmax - b)) ** 2
    return scale * out


def peck_force(
    law: PeckLaw,
    fmax: float,
    length: np.ndarray | float,
    velocity: np.ndarray | float,
    u: np.ndarray | float,
) -> np.ndarray:
    """Peck muscle **tension** (N, positive pulls): Fmax (u FL + FP) + d v (thesis eqs. 2.5-2.6).

    The exact law, with the cosine FL; the MuJoCo model equals it up to the FL fit error (see
    :func:`muscle_fl_curve`). MuJoCo's actuator/tendon force is the negative of this.
    """
    l = np.asarray(length, float)
    return fmax * (np.asarray(u, float) * law.active(l) + law.passive(l)) + law.damping * np.asarray(
        velocity, float
    )


# ---------------------------------------------------------------------------------------------
# Spec builders


def add_tendon(
    spec: mujoco.MjSpec,
    name: str,
    sites: Sequence[str],
    *,
    rgba: Sequence[float] | None = None,
    width: float | None = None,
) -> mujoco.MjsTendon:
    """Add a spatial tendon through the named (existing) sites, in order; no passive properties."""
    if len(sites) < 2:
        raise ValueError(f"tendon {name!r} needs at least 2 sites, got {len(sites)}")
    tendon = spec.add_tendon(name=name)
    for s in sites:
        tendon.wrap_site(s)
    if rgba is not None:
        tendon.rgba = list(map(float, rgba))
    if width is not None:
        tendon.width = _r6(width)
    return tendon


def _add_tendon_actuator(spec: mujoco.MjSpec, name: str) -> mujoco.MjsActuator:
    act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_TENDON)
    act.dyntype = mujoco.mjtDyn.mjDYN_NONE
    act.biastype = mujoco.mjtBias.mjBIAS_NONE
    act.ctrlrange = [0.0, 1.0]
    act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
    return act


def _check_law(name: str, fmax: float, law: PeckLaw) -> None:
    problems = []
    if not fmax > 0:
        problems.append(f"fmax {fmax} <= 0")
    if not law.opt_length > 0:
        problems.append(f"opt_length {law.opt_length} <= 0")
    if not law.max_length > law.opt_length:
        problems.append(f"max_length {law.max_length} <= opt_length {law.opt_length}")
    if not 0.0 <= law.tendon_ratio < 1.0:
        problems.append(f"tendon_ratio {law.tendon_ratio} not in [0, 1)")
    if law.passive_fraction < 0 or law.damping < 0:
        problems.append("negative passive_fraction or damping")
    if problems:
        raise ValueError(f"muscle {name!r}: " + "; ".join(problems))


def add_peck_muscle(
    spec: mujoco.MjSpec,
    name: str,
    sites: Sequence[str],
    fmax: float,
    law: PeckLaw,
    *,
    passive: PassiveMode = "saturating",
    fl_fit: FlFit = "support",
    rgba: Sequence[float] | None = None,
    width: float | None = None,
) -> MuscleHandles:
    """Add a Peck muscle: tendon ``name`` through ``sites`` plus actuator ``name`` on it.

    Args:
        fmax: maximum active force, N.
        law: Peck parameters (lengths of the whole tendon path, m; damping N s/m).
        passive: ``"saturating"`` (exact ramp-then-constant via a companion tendon ``<name>_sat``)
            or ``"linear"`` (one dead-band spring, keeps rising beyond lmax).
        fl_fit: FL bump parameters, see :data:`FL_FITS`.

    Sets ``spec.compiler.LRopt.useexisting = True`` so the compiler keeps the explicit lengthrange.
    See the module docstring for the parameterisation and its accuracy.
    """
    _check_law(name, fmax, law)
    if passive not in ("saturating", "linear"):
        raise ValueError(f"passive must be 'saturating' or 'linear', got {passive!r}")
    scale, lmin, lmax_fl = FL_FITS[fl_fit]
    spec.compiler.LRopt.useexisting = True

    tendon = add_tendon(spec, name, sites, rgba=rgba, width=width)
    pf, lopt, lmax = law.passive_fraction, _r6(law.opt_length), _r6(law.max_length)
    k = _r6(fmax * pf / (lmax - lopt)) if pf > 0 else 0.0
    if k > 0:
        tendon.stiffness = [k, 0.0, 0.0]
        tendon.springlength = [SPRING_DEADBAND_LOW, lopt]
    if law.damping > 0:
        tendon.damping = [_r6(law.damping), 0.0, 0.0]

    sat = None
    if k > 0 and passive == "saturating":
        sat = add_tendon(spec, name + _SAT_SUFFIX, sites, rgba=(0.0, 0.0, 0.0, 0.0), width=width)
        sat.stiffness = [-k, 0.0, 0.0]
        sat.springlength = [SPRING_DEADBAND_LOW, lmax]

    act = _add_tendon_actuator(spec, name)
    act.gaintype = mujoco.mjtGain.mjGAIN_MUSCLE
    lr = [_r6(x) for x in peck_length_range(law)]
    act.lengthrange = lr
    # gainprm = (range0, range1, force, scale, lmin, lmax, vmax, fpmax, fvmax)
    prm = [FL_RANGE[0], FL_RANGE[1], _r6(scale * fmax), 1.0, lmin, lmax_fl, MUSCLE_VMAX, _FPMAX_UNUSED, 1.0]
    gp = np.zeros(10)
    gp[:9] = prm
    act.gainprm = gp.tolist()
    return MuscleHandles(name, "peck", name, name, None if sat is None else sat.name)


def add_constant_force_fibre(
    spec: mujoco.MjSpec,
    name: str,
    sites: Sequence[str],
    fmax: float,
    *,
    rgba: Sequence[float] | None = None,
    width: float | None = None,
) -> MuscleHandles:
    """Add a constant-force fibre: tendon ``name`` + fixed-gain actuator, tension Fmax u (u in [0, 1])."""
    if not fmax > 0:
        raise ValueError(f"fibre {name!r}: fmax {fmax} <= 0")
    add_tendon(spec, name, sites, rgba=rgba, width=width)
    act = _add_tendon_actuator(spec, name)
    act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
    gp = np.zeros(10)
    gp[0] = -_r6(fmax)
    act.gainprm = gp.tolist()
    return MuscleHandles(name, "constant", name, name)


# ---------------------------------------------------------------------------------------------
# Force model of a compiled model (for the inverse solver)


def tendon_passive_force(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Scalar passive force (N) of every tendon at the current state, MuJoCo sign (< 0 pulls).

    Dead-band polynomial spring plus polynomial damper, as in ``mj_passive``; the tendon's share of
    ``qfrc_passive`` is ``ten_J.T @ f``. Needs ``ten_length``/``ten_velocity`` (after
    ``mj_forward`` or ``mj_fwdVelocity``). Honours the spring/damper disable flags. Refuses
    MuJoCo 4.1 cables (spatial tendons with ``springlength = "0 L"``, L > 0), whose smoothed
    pull-only tension is not this piecewise law; frankmj writes ``"eps L"`` instead.
    """
    nt = model.ntendon
    f = np.zeros(nt)
    if nt == 0:
        return f
    spring = model.tendon_lengthspring
    spatial = model.wrap_type[model.tendon_adr] != int(mujoco.mjtWrap.mjWRAP_JOINT)
    sprung = (model.tendon_stiffness > 0) | (model.tendon_damping > 0)
    cables = np.flatnonzero(spatial & sprung & (spring[:, 0] == 0) & (spring[:, 1] > 0))
    if len(cables):
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_TENDON, int(t)) for t in cables[:3]]
        raise ValueError(f"tendons {names} are MuJoCo cables (springlength '0 L'): their tension is "
                         "not the dead-band spring this force model computes")
    length, vel = np.asarray(data.ten_length), np.asarray(data.ten_velocity)
    disabled = int(model.opt.disableflags)
    if not disabled & int(mujoco.mjtDisableBit.mjDSBL_SPRING):
        lo = model.tendon_lengthspring[:, 0].copy()
        hi = model.tendon_lengthspring[:, 1].copy()
        plastic = getattr(data, "plastic", None)
        for t in np.flatnonzero(model.tendon_plasticadr >= 0):
            adr = int(model.tendon_plasticadr[t])
            lo[t], hi[t] = plastic[adr], plastic[adr + 1]
        x = np.where(length > hi, length - hi, np.where(length < lo, length - lo, 0.0))
        poly = model.tendon_stiffnesspoly.reshape(nt, -1)
        f -= model.tendon_stiffness * x
        for p in range(poly.shape[1]):
            f -= poly[:, p] * x ** (p + 2)
    if not disabled & int(mujoco.mjtDisableBit.mjDSBL_DAMPER):
        poly = model.tendon_dampingpoly.reshape(nt, -1)
        f -= model.tendon_damping * vel
        for p in range(poly.shape[1]):
            n = p + 2
            f -= poly[:, p] * (vel * np.abs(vel) ** (n - 1) if n % 2 == 0 else vel**n)
    return f


def _tendon_path_keys(model: mujoco.MjModel) -> list[tuple]:
    keys = []
    for t in range(model.ntendon):
        a, n = int(model.tendon_adr[t]), int(model.tendon_num[t])
        keys.append(
            tuple(
                (int(model.wrap_type[w]), int(model.wrap_objid[w]), float(model.wrap_prm[w]))
                for w in range(a, a + n)
            )
        )
    return keys


def actuator_force_model(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """Per-actuator (gain, bias) with muscle force F = gain * u + bias at the current state.

    MuJoCo sign (F < 0 pulls); u is the (clamped) control of the actuator, ``data.ctrl`` at
    ``model.actuator_ctrladr``. ``gain`` is the actuator gain (fixed, affine or muscle gaintype);
    ``bias`` is the actuator bias (none/affine/muscle) **plus the passive forces of every tendon that
    runs on the same path as the actuator's tendon** (the muscle tendon and its ``_sat`` companion),
    each path counted once, on its lowest-numbered actuator, divided by the actuator's gear. These
    tendon forces are also in ``qfrc_passive``: don't add both. The force an actuator adds to the
    joints is ``actuator_moment[i] * F`` (gear included in the moment).

    Requires ``dyntype="none"`` actuators and valid position/velocity quantities (``mj_forward``).
    Force clamping (``forcerange``) is not modelled; the actuators of this module have none.
    """
    nu = model.nu
    gain, bias = np.zeros(nu), np.zeros(nu)
    ten_f = tendon_passive_force(model, data)
    keys = _tendon_path_keys(model)
    claimed: set[tuple] = set()
    for i in range(nu):
        if model.actuator_dyntype[i] != mujoco.mjtDyn.mjDYN_NONE:
            raise ValueError(f"actuator {i} has activation dynamics; force is not affine in ctrl")
        ln, vel = float(data.actuator_length[i]), float(data.actuator_velocity[i])
        gp, bp = model.actuator_gainprm[i], model.actuator_biasprm[i]
        lr, acc0 = model.actuator_lengthrange[i], float(model.actuator_acc0[i])
        gt, bt = model.actuator_gaintype[i], model.actuator_biastype[i]
        if gt == mujoco.mjtGain.mjGAIN_FIXED:
            gain[i] = gp[0]
        elif gt == mujoco.mjtGain.mjGAIN_AFFINE:
            gain[i] = gp[0] + gp[1] * ln + gp[2] * vel
        elif gt == mujoco.mjtGain.mjGAIN_MUSCLE:
            gain[i] = mujoco.mju_muscleGain(ln, vel, lr, acc0, gp[:9])
        else:
            raise NotImplementedError(f"actuator {i}: gaintype {gt} not supported")
        if bt == mujoco.mjtBias.mjBIAS_AFFINE:
            bias[i] = bp[0] + bp[1] * ln + bp[2] * vel
        elif bt == mujoco.mjtBias.mjBIAS_MUSCLE:
            bias[i] = mujoco.mju_muscleBias(ln, lr, acc0, bp[:9])
        elif bt != mujoco.mjtBias.mjBIAS_NONE:
            raise NotImplementedError(f"actuator {i}: biastype {bt} not supported")
        if model.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_TENDON:
            key = keys[int(model.actuator_trnid[i, 0])]
            if key not in claimed:
                claimed.add(key)
                same = [t for t, k in enumerate(keys) if k == key]
                bias[i] += ten_f[same].sum() / float(model.actuator_gear[i, 0])
    return gain, bias
