"""Map the FRANK soft-tissue laws (Tang 2017, Table 2.2) onto MuJoCo 4.0.1 flex elasticity.

Units: stresses and moduli in Pa, ``damping`` (stiffness-proportional Rayleigh β) in s,
mass-proportional Rayleigh α in 1/s, density in kg/m³. Strains are engineering strains.

MuJoCo's two 3D laws (measured on the 4.0.1 wheel)
--------------------------------------------------
Both use the Lamé parameters of ``young`` E and ``poisson`` ν,
``μ = E/(2(1+ν))``, ``λ = Eν/((1+ν)(1-2ν))`` (the 4.0 changelog: 3D SVK used 2λ before 4.0).

* ``elastic3d=0``, Saint Venant–Kirchhoff (default; XMLreference "flex/elasticity"):
  ``Ψ = μ tr(ε²) + λ/2 tr(ε)²``, ε the Green strain, so ``P = F(2μ ε + λ tr(ε) I)``.
* ``elastic3d=1``, "simplified Stable Neo-Hookean" (MjSpec only, needs ``integrator="discrete"``,
  not writable to MJCF). The docs give no formula; the nodal forces of a single tet under random
  homogeneous deformations match, to round-off (``tests/mjcf/test_material.py``),
  ``P = μF + λ'(J - α) J F⁻ᵀ`` with ``λ' = λ + μ`` and ``α = 1 + μ/λ'``, i.e. the energy
  ``Ψ = μ/2 (I_C - 3) + λ'/2 (J - α)²`` (Smith et al. 2018 without the log term, Lamé
  re-parameterised so that it linearises to linear elasticity with (λ, μ)).

Mapping
-------
* **Mooney–Rivlin** ``W = C10(Ī1-3) + C01(Ī2-3) + C20(Ī1-3)² + K/2 (J-1)²``: the small-strain shear
  modulus is matched, ``μ = 2(C10 + C01)`` (tongue 2074 Pa, face 5000 Pa). ArtiSynth enforces
  per-element incompressibility on top of K, so ν is chosen for near-incompressibility, not from K:
  **ν = 0.49** by default (E = 2μ(1+ν): tongue 6181 Pa, face 14.9 kPa). Why 0.49 and not higher or
  lower (flex notes §2 and the tongue appendices): with SNH + discrete the tongue is stable up to
  dt = 10–20 ms at 0.49 with V/V0 ≥ 0.98 even under 1 N tendon loads, while 0.45 diverged at
  dt = 10 ms under the same loads and lost up to 10 % volume; the locking cost of 0.49 is moderate
  with the 5-tet split (tip deflection / Timoshenko 0.72 at 0.49, 0.79 at 0.45; 6-tet 0.30), and
  grows fast above it (0.64 at 0.499). Without the incompressibility constraint
  (``incompressible=False``) ν follows from K: ``ν = (3K - 2μ)/(6K + 2μ)`` (0.41 for K = 10·C10).
  C20 (strain stiffening, +10 % tangent at 20 % stretch) has no MuJoCo counterpart: it is the main
  error at larger strain (table below). ArtiSynth's activation stiffening (C10, C20, K × up to 10)
  maps onto scaling ``young`` per element (``m.flex_stiffness`` at run time, notes appendix).
* **Linear** (soft palate, ArtiSynth's corotated ``LinearMaterial``): E and ν as given; SNH and
  SVK both reduce to it at small strain.
* ``damping`` = the ArtiSynth stiffness-proportional β (both are D = βK).
* **Mass-proportional α has no flex equivalent.** Joint damping on a flex vertex body is refused
  ("flex vertex/node body 'v0' cannot have joint damping"). Measured on 4.0.1 (5-tet block, SNH,
  discrete, dt 5 ms; uniform velocity decays as 1/(1+α dt)^n = implicit when the damping is a
  model element; ``to_xml`` + reload works for all of them):

  ==============================================================  ========  ===========  =====
  realisation                                                     saved     integration  notes
  ==============================================================  ========  ===========  =====
  ``qfrc_applied = -α·dof_M0·qvel`` before each step (notes' way)  no        explicit     runtime loop needed
  one fixed tendon per slide joint, ``damping = α m_i``             yes       implicit     3 tendons per node
  ``general`` actuator, ``biastype=affine``, ``biasprm=0 0 -α m_i`` yes       implicit     3 actuators per node (pollutes nu)
  slide joints with ``damping = α m_i`` on a parent body, vertex    yes       implicit     **recommended**; Newton fast path
  body a jointless child at its origin                                                      kept (``efm_active=1``)
  global ``viscosity`` + per-body inertia sized so 6πβr = α m_i      yes       implicit     hack; damps rigid bodies too
  ==============================================================  ========  ===========  =====

  Recommendation for the writer: give each free FE node a parent body ``s<i>`` carrying the mass
  and the three world-axis slides with ``damping = α·m_i`` (N·s/m), and make the flex vertex body
  ``v<i>`` a jointless child of it (sites go on ``v<i>``). It survives saving, is integrated
  implicitly and adds no tendons or actuators. Fallback: fixed-tendon damping.

Error of the mapped law (:func:`uniaxial_comparison`): uniaxial stress, axial Cauchy stress of
the MuJoCo law (lateral stress solved to zero) against incompressible Mooney–Rivlin (ArtiSynth's
hard constraint), ``mujoco/ref - 1`` (< 0: MuJoCo softer). Tongue and face have the same C20/C10
ratio (0.47), so the same relative errors:

==============  =======  =======  =======  =======  =======  =======
law, ν          -20 %    -10 %    -1 %     +1 %     +10 %    +20 %
==============  =======  =======  =======  =======  =======  =======
SNH, 0.49       -12.1 %  -3.5 %   -0.7 %   -0.7 %   -3.3 %   -9.8 %
SNH, 0.45       -14.0 %  -5.9 %   -3.3 %   -3.4 %   -6.1 %   -12.6 %
SVK, 0.49       -47.1 %  -24.9 %  -3.1 %   +1.8 %   +24.2 %  +50.3 %
SVK, 0.45       -47.9 %  -26.4 %  -5.7 %   -1.0 %   +19.8 %  +43.1 %
==============  =======  =======  =======  =======  =======  =======

* SNH at ν = 0.49 is within 12.1 % over ±20 % and within 3.5 % over ±10 % strain. The error is the
  missing C20 stiffening (both tension and compression are softer) plus, at small strain, the
  uniaxial modulus ``2μ(1+ν)`` instead of ``3μ`` (-0.7 % at 0.49, -3.3 % at 0.45). Matching E = 3μ
  instead of μ would shift all SNH rows by +0.7 % (not done: the shear modulus is what the thesis
  specifies).
* SVK is off by up to 50 % (it softens in compression, stiffens in tension) and collapses at large
  compression (notes §2): use SNH (``elastic3d=1``).
* Soft palate (linear E 15 kPa, ν 0.49, against ArtiSynth's corotated linear law, whose nominal
  stress is E(λ-1)): SNH -22.7 / -10.5 / -1.0 / -1.0 / -9.3 / -17.8 %; that reference is itself
  only a small-strain law, so the difference beyond a few % strain is not a mapping error.

:data:`DOCUMENTED_MAX_ERROR` holds the ±20 % bounds (tongue, face) that the tests check.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, Union

import numpy as np
from scipy.optimize import brentq

from converter.errors import InputError

__all__ = [
    "MooneyRivlin",
    "LinearElastic",
    "Material",
    "FlexElasticity",
    "UniaxialPoint",
    "TONGUE",
    "FACE",
    "SOFT_PALATE",
    "INCOMPRESSIBLE_POISSON",
    "DOCUMENTED_MAX_ERROR",
    "DOCUMENTED_MAX_ERROR_10",
    "lame",
    "flex_elasticity",
    "mujoco_pk1",
    "uniaxial_comparison",
    "max_uniaxial_error",
]

INCOMPRESSIBLE_POISSON = 0.49
"""ν used for materials that ArtiSynth keeps incompressible (see the module docstring)."""

DOCUMENTED_MAX_ERROR = {1: 0.125, 0: 0.51}
"""Largest |relative Cauchy-stress error| over ±10–20 % uniaxial strain, per ``elastic3d``, for
the tongue and face mappings at ν = 0.49 (module docstring table: 12.1 % SNH, 50.3 % SVK)."""

DOCUMENTED_MAX_ERROR_10 = {1: 0.036, 0: 0.25}
"""The same over ±10 % strain (3.5 % SNH, 24.9 % SVK)."""

SNH, SVK = 1, 0


@dataclass(frozen=True)
class MooneyRivlin:
    """ArtiSynth ``MooneyRivlinMaterial``: ``W = C10(Ī1-3) + C01(Ī2-3) + C11(Ī1-3)(Ī2-3) +
    C20(Ī1-3)² + C02(Ī2-3)² + K/2 (J-1)²`` (Pa). ``incompressible``: ArtiSynth's hard
    per-element volume constraint is on. ``alpha`` (1/s) / ``beta`` (s): Rayleigh damping."""

    name: str
    c10: float
    c20: float = 0.0
    c01: float = 0.0
    c11: float = 0.0
    c02: float = 0.0
    bulk: float = 0.0
    incompressible: bool = True
    density: float = 1040.0
    alpha: float = 0.0
    beta: float = 0.0

    @property
    def shear_modulus(self) -> float:
        """Small-strain shear modulus ``2(C10 + C01)`` (Pa)."""
        return 2.0 * (self.c10 + self.c01)


@dataclass(frozen=True)
class LinearElastic:
    """ArtiSynth (corotated) ``LinearMaterial``: Young's modulus (Pa), Poisson's ratio, damping."""

    name: str
    young: float
    poisson: float
    density: float = 1040.0
    alpha: float = 0.0
    beta: float = 0.0

    @property
    def shear_modulus(self) -> float:
        """``E / (2(1+ν))`` (Pa)."""
        return self.young / (2.0 * (1.0 + self.poisson))


Material = Union[MooneyRivlin, LinearElastic]

TONGUE = MooneyRivlin("tongue", c10=1037.0, c20=486.0, bulk=10370.0, incompressible=True,
                      density=1040.0, alpha=40.0, beta=0.03)
"""Tongue (Buchaillard 2009; ``HexTongueDemo.setTongueProperties``)."""

FACE = MooneyRivlin("face", c10=2500.0, c20=1175.0, bulk=25000.0, incompressible=True,
                    density=1040.0, alpha=19.0, beta=0.055)
"""Face (``BadinFaceDemo.setFaceProperties``)."""

SOFT_PALATE = LinearElastic("soft_palate", young=15000.0, poisson=0.49, density=1040.0, alpha=1.0, beta=0.03)
"""Soft palate, palateV2 (linear, not incompressible)."""


@dataclass(frozen=True)
class FlexElasticity:
    """MuJoCo flex elasticity for one part.

    ``young`` (Pa), ``poisson``, ``damping`` (s, stiffness-proportional), ``elastic3d`` (1 SNH,
    0 SVK), plus what the writer needs besides: ``mass_damping`` α (1/s, to be realised as in the
    module docstring), ``density`` (kg/m³), and ``notes`` (how the numbers were chosen).
    """

    young: float
    poisson: float
    damping: float
    elastic3d: int
    mass_damping: float
    density: float
    notes: str

    @property
    def mu(self) -> float:
        """Shear modulus μ (Pa)."""
        return lame(self.young, self.poisson)[1]

    @property
    def lam(self) -> float:
        """First Lamé parameter λ (Pa)."""
        return lame(self.young, self.poisson)[0]


def lame(young: float, poisson: float) -> tuple[float, float]:
    """Lamé parameters ``(λ, μ)`` (Pa) from E (Pa) and ν ∈ [0, 0.5) as MuJoCo defines them."""
    if not 0.0 <= poisson < 0.5:
        raise InputError(f"poisson must be in [0, 0.5), got {poisson}")
    return young * poisson / ((1 + poisson) * (1 - 2 * poisson)), young / (2 * (1 + poisson))


def flex_elasticity(material: Material, *, poisson: float | None = None, elastic3d: int = SNH) -> FlexElasticity:
    """MuJoCo flex elasticity for ``material`` (see the module docstring for the mapping).

    Args:
        material: a :class:`MooneyRivlin` or :class:`LinearElastic`.
        poisson: override ν (default: :data:`INCOMPRESSIBLE_POISSON` for incompressible
            Mooney–Rivlin, ν from K for compressible Mooney–Rivlin, the material's ν for linear).
        elastic3d: 1 Stable Neo-Hookean (default; needs ``integrator="discrete"``, set it on the
            spec after loading XML or save MJB), 0 Saint Venant–Kirchhoff.
    """
    if elastic3d not in (SNH, SVK):
        raise InputError(f"elastic3d must be 0 (SVK) or 1 (SNH), got {elastic3d}")
    law = "Stable Neo-Hookean (elastic3d=1, integrator='discrete')" if elastic3d else "Saint Venant-Kirchhoff"
    if isinstance(material, MooneyRivlin):
        mu = material.shear_modulus
        if mu <= 0:
            raise InputError(f"{material.name}: C10 + C01 must be positive")
        if poisson is not None:
            nu, why = poisson, "given"
        elif material.incompressible:
            nu, why = INCOMPRESSIBLE_POISSON, "near-incompressible (ArtiSynth enforces element incompressibility)"
        else:
            k = material.bulk
            nu, why = (3 * k - 2 * mu) / (6 * k + 2 * mu), f"from K = {k:g} Pa"
        young = 2.0 * mu * (1.0 + nu)
        notes = (f"{material.name}: Mooney-Rivlin C10={material.c10:g} C20={material.c20:g} Pa -> {law}, "
                 f"mu = 2(C10+C01) = {mu:g} Pa, nu = {nu:g} ({why}), E = 2 mu (1+nu) = {young:.6g} Pa; "
                 f"C20 stiffening not represented")
    elif isinstance(material, LinearElastic):
        nu = material.poisson if poisson is None else poisson
        young = material.young
        notes = f"{material.name}: linear E={young:g} Pa nu={nu:g} -> {law} (same small-strain law)"
    else:
        raise InputError(f"unsupported material {type(material).__name__}")
    lame(young, nu)  # validates nu
    notes += (f"; damping = beta = {material.beta:g} s; mass damping alpha = {material.alpha:g} 1/s must be "
              "realised outside the flex (slide-joint damping on a parent body of each vertex body)")
    return FlexElasticity(young=float(young), poisson=float(nu), damping=float(material.beta),
                          elastic3d=int(elastic3d), mass_damping=float(material.alpha),
                          density=float(material.density), notes=notes)


# --------------------------------------------------------------------------------------------
# constitutive laws


def mujoco_pk1(f: np.ndarray, young: float, poisson: float, elastic3d: int) -> np.ndarray:
    """First Piola–Kirchhoff stress (Pa) of MuJoCo's 3D flex law for deformation gradients ``f``
    ``(..., 3, 3)`` (SNH / SVK as in the module docstring)."""
    lam, mu = lame(young, poisson)
    f = np.asarray(f, dtype=np.float64)
    eye = np.eye(3)
    if elastic3d == SNH:
        lp = lam + mu
        a = 1.0 + mu / lp
        j = np.linalg.det(f)
        cof = j[..., None, None] * np.swapaxes(np.linalg.inv(f), -1, -2)
        return mu * f + lp * (j - a)[..., None, None] * cof
    e = 0.5 * (np.swapaxes(f, -1, -2) @ f - eye)
    tr = np.trace(e, axis1=-2, axis2=-1)[..., None, None]
    return f @ (2 * mu * e + lam * tr * eye)


@dataclass(frozen=True)
class UniaxialPoint:
    """One uniaxial-stress comparison: axial engineering ``strain``; Cauchy (``sigma_*``) and
    nominal (``nominal_*``) axial stress in Pa of the reference and the MuJoCo law; relative errors
    ``mujoco/ref - 1`` (> 0: MuJoCo stiffer, in tension and in compression); the MuJoCo law's
    lateral stretch and volume ratio J."""

    strain: float
    sigma_ref: float
    sigma_mj: float
    nominal_ref: float
    nominal_mj: float
    err_cauchy: float
    err_nominal: float
    lateral_stretch: float
    volume_ratio: float


def _reference_uniaxial(material: Material, stretch: float) -> tuple[float, float]:
    """Cauchy and nominal axial stress (Pa) of the reference (ArtiSynth) law at ``stretch``."""
    if isinstance(material, LinearElastic):
        # corotated linear: nominal axial stress E (λ - 1), lateral stretch 1 - ν(λ - 1)
        s = 1.0 - material.poisson * (stretch - 1.0)
        nominal = material.young * (stretch - 1.0)
        return nominal * stretch / (stretch * s * s), nominal
    m = material
    if m.c11 or m.c02 or m.c01:
        raise InputError("uniaxial reference implemented for C10/C20 Mooney-Rivlin only")

    def stress(s: float) -> tuple[float, float]:
        j = stretch * s * s
        ib = j ** (-2.0 / 3.0) * (stretch**2 + 2 * s * s)
        w1 = m.c10 + 2 * m.c20 * (ib - 3.0)
        dev = 2.0 / j * w1 * j ** (-2.0 / 3.0) * (stretch**2 - s * s)
        p = m.bulk * (j - 1.0)
        return dev * 2.0 / 3.0 + p, -dev / 3.0 + p  # σ11, σ22

    if m.incompressible or m.bulk <= 0:
        ib = stretch**2 + 2.0 / stretch
        sigma = 2.0 * (m.c10 + 2 * m.c20 * (ib - 3.0)) * (stretch**2 - 1.0 / stretch)
        return sigma, sigma / stretch
    s = brentq(lambda s_: stress(s_)[1], 0.3, 3.0)
    sigma = stress(s)[0]
    return sigma, sigma * s * s  # nominal = σ · J / λ = σ s²


def _mujoco_uniaxial(fe: FlexElasticity, stretch: float) -> tuple[float, float, float]:
    """Cauchy, nominal axial stress (Pa) and lateral stretch of MuJoCo's law (lateral stress 0)."""

    def pk1(s: float) -> np.ndarray:
        return mujoco_pk1(np.diag([stretch, s, s]), fe.young, fe.poisson, fe.elastic3d)

    s = brentq(lambda s_: pk1(s_)[1, 1], 0.5, 1.5)
    p11 = float(pk1(s)[0, 0])
    j = stretch * s * s
    return p11 * stretch / j, p11, s


def uniaxial_comparison(
    material: Material, fe: FlexElasticity | None = None, strains: Sequence[float] = (-0.2, -0.1, 0.1, 0.2)
) -> list[UniaxialPoint]:
    """Uniaxial-stress comparison of the mapped MuJoCo law against the material's own law.

    ``fe`` defaults to :func:`flex_elasticity` of ``material``. Incompressible Mooney–Rivlin is
    compared in its incompressible limit (ArtiSynth's hard constraint); the MuJoCo law is solved
    for zero lateral stress.
    """
    fe = flex_elasticity(material) if fe is None else fe
    out = []
    for e in strains:
        lam = 1.0 + float(e)
        s_ref, n_ref = _reference_uniaxial(material, lam)
        s_mj, n_mj, lat = _mujoco_uniaxial(fe, lam)
        out.append(UniaxialPoint(
            strain=float(e), sigma_ref=s_ref, sigma_mj=s_mj, nominal_ref=n_ref, nominal_mj=n_mj,
            err_cauchy=s_mj / s_ref - 1.0, err_nominal=n_mj / n_ref - 1.0,
            lateral_stretch=lat, volume_ratio=lam * lat * lat,
        ))
    return out


def max_uniaxial_error(material: Material, fe: FlexElasticity | None = None,
                       strains: Sequence[float] = (-0.2, -0.1, 0.1, 0.2)) -> float:
    """Largest |relative Cauchy-stress error| of :func:`uniaxial_comparison`."""
    return max(abs(p.err_cauchy) for p in uniaxial_comparison(material, fe, strains))
