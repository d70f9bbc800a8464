"""The subject pipeline (thesis §3.2, Fig. 3.10): align, establish correspondences, transfer the
anatomy by SPFFD per subgroup (Table 3.4), transfer the function, write the MJCF folder and report.

Stages (timed in :attr:`SubjectResult.timings`, seconds): ``load`` (subject files), ``template``,
``alignment``, ``registration`` (all groups), ``transfer``, ``export`` (MJCF) and ``report``.

Subgroups: each template part is *deformed* by at most one group (its ``source`` list); a group's
``reference`` parts with a subject surface (or landmarks) give the correspondences. A part in no
group, or in a group without any correspondence, is carried along by the initial similarity only.
The default grouping follows Table 3.4 (MRI/CT groups 1 and 3; the larynx group 2 has no template
parts yet): soft tissue (tongue, soft palate, airway) and bones (with the face, which is attached
to the jaw); the tongue is also a reference of the bone group, as in the thesis.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from converter.errors import InputError
from converter.quality import mesh_quality
from converter.registration import Component, Landmarks, QualityControlConfig, TriangleSurface, establish_pairs, transfer
from converter.registration.establishment import EstablishmentConfig
from converter.registration.metrics import surface_distance
from converter.registration.proximity import TriangleMeshIndex
from converter.registration.rigid import principal_frame
from converter.registration.spffd import FfdConfig
from converter.subject.alignment import Alignment, UnitChoice, align_subject, detect_units, given_alignment
from converter.subject.manifest import GroupSpec, SubjectInput, load_subject
from converter.subject.parts import PartGeometry, compact, template_parts
from converter.subject.transfer import transfer_template
from converter.template.model import Template

FloatArray = np.ndarray

DEFAULT_GROUPS: tuple[GroupSpec, ...] = (
    GroupSpec("soft_tissue", ("tongue", "soft_palate", "airway"), ("tongue", "soft_palate", "airway")),
    GroupSpec("bones", ("jaw", "maxilla", "hyoid", "tongue"), ("maxilla", "jaw", "hyoid", "face")),
)
"""Thesis Table 3.4 restricted to the template's parts (groups MRI1/CT1 and MRI3/CT3). The cranium
(no segmentation in the thesis, and far from the other parts) is carried along by the alignment."""

MONITOR_POINTS = 600
"""Surface nodes per reference component sampled by the stop criterion's distance monitor."""

STOP_D_MEAN_MM = 0.45
"""Stop the deformation transfer once every reference component is this close (thesis §3.2.6)."""


@dataclass(frozen=True)
class Settings:
    """Registration settings of one preset."""

    establishment: EstablishmentConfig
    ffd: FfdConfig
    finest_spacing: float
    iterations_per_level: int
    stop_mm: float = STOP_D_MEAN_MM
    quality_retry: float = 3.0
    quality_retries: int = 2

    def ffd_for(self, extent: float, quality_weight: float | None = None) -> FfdConfig:
        """The FFD settings for a group whose nodes span ``extent`` (m): enough levels that the
        finest lattice spacing is at most :attr:`finest_spacing` (m)."""
        cfg = self.ffd
        coarse = extent * (1 + 2 * cfg.margin) / cfg.initial_cells
        levels = max(2, int(np.ceil(np.log2(max(coarse / self.finest_spacing, 1.0)))) + 1)
        q = cfg.quality
        if q is not None and quality_weight is not None:
            q = QualityControlConfig(**{**q.__dict__, "weight": quality_weight})
        return FfdConfig(**{**cfg.__dict__, "max_levels": levels, "max_iterations": levels * self.iterations_per_level,
                            "level_iterations": self.iterations_per_level, "quality": q})


SETTINGS: dict[str, Settings] = {
    "fast": Settings(EstablishmentConfig(w_step=0.1, max_iterations=25),
                     FfdConfig(w_reg=0.02, quality=QualityControlConfig(weight=3.0)), finest_spacing=0.008, iterations_per_level=8),
    "standard": Settings(EstablishmentConfig(w_step=0.05, max_iterations=60),
                         FfdConfig(w_reg=0.02, quality=QualityControlConfig(weight=3.0)), finest_spacing=0.005, iterations_per_level=15),
}


@dataclass(frozen=True)
class BuildOptions:
    """``settings`` overrides the subject's preset; ``template`` a prebuilt template (tests);
    ``groups`` overrides the subgroups; ``stop_mm`` the early-stop mean distance (mm)."""

    settings: str | None = None
    template: Template | None = None
    groups: tuple[GroupSpec, ...] | None = None
    stop_mm: float | None = None


@dataclass
class GroupResult:
    """One subgroup's run: its reference and deformed parts, iterations and whether it stopped early."""

    name: str
    reference: list[str]
    source: list[str]
    iterations: int
    stopped: bool
    wall_s: float
    min_jacobian: float | None
    levels: int = 0
    stages_s: dict[str, float] = field(default_factory=dict)


@dataclass
class SubjectResult:
    """Everything the pipeline produced (positions in the output frame, m)."""

    subject: SubjectInput
    template: Template
    parts: dict[str, PartGeometry]
    units: UnitChoice | None
    alignment: Alignment
    targets: dict[str, TriangleSurface]
    start: dict[str, FloatArray]
    positions: dict[str, FloatArray]
    groups: list[GroupResult]
    registration: dict[str, dict[str, float]]
    quality: dict[str, dict[str, dict[str, float | int]]]
    model: Template
    timings: dict[str, float] = field(default_factory=dict)

    def summary(self, model_path: str | None = None) -> dict[str, object]:
        """The ``--json`` object of ``frankmj build-subject``."""
        a = self.alignment
        return {
            "subject": self.subject.name,
            "units": {"unit": self.units.unit if self.units else "given matrix", "detected": bool(self.units and self.units.detected)},
            "alignment": {"scale": a.scale, "residual_mm": a.residual_mm, "trimmed_mm": a.trimmed_mm, "reference": a.reference,
                          "candidates": a.candidates, "given": a.given, "per_organ_mm": a.per_organ_mm, "matrix": np.round(a.matrix(), 9).tolist()},
            "registration": self.registration,
            "quality": {n: q["subject"] for n, q in self.quality.items()},
            "quality_template": {n: q["template"] for n, q in self.quality.items()},
            "groups": [g.__dict__ for g in self.groups],
            "timings_s": self.timings,
            "wall_s": float(sum(self.timings.values())),
            "model": model_path,
        }


def resolve_groups(groups: tuple[GroupSpec, ...], parts: dict[str, PartGeometry]) -> list[GroupSpec]:
    """Groups restricted to the available parts; parts in no group's source list join none."""
    out = []
    for g in groups:
        ref = tuple(p for p in g.reference if p in parts)
        src = tuple(p for p in g.source if p in parts)
        if src:
            out.append(GroupSpec(g.name, ref, src))
    return out


def registration_error(x: FloatArray, x0: FloatArray, faces: np.ndarray, target: TriangleSurface, geometry: str) -> dict[str, object]:
    """Table 3.5 row (mm) of one reference component at registered nodes ``x`` (aligned: ``x0``).

    Complete targets: distances from the component's surface vertices to the target (and back).
    Partial targets: from the target's vertices to the registered surface, leaving out target
    vertices whose closest point lies on the surface's open boundary (no counterpart there)."""
    if geometry == "complete":
        idx = TriangleMeshIndex(target.vertices, target.faces)
        d = surface_distance(x, faces, idx)
        d0 = surface_distance(x0, faces, idx)
        return {"d_mean_mm": d.mean, "d_max_mm": d.max, "sigma_mm": d.std, "d_back_mean_mm": d.back_mean,
                "aligned_d_mean_mm": d0.mean, "geometry": geometry}

    def back(nodes: FloatArray) -> FloatArray:
        v, f = compact(nodes, faces)
        cp = TriangleMeshIndex(v, f, k=8).query(target.vertices)
        keep = ~cp.on_boundary
        return cp.distance[keep if keep.sum() >= 10 else slice(None)] * 1e3

    d, d0 = back(x), back(x0)
    return {"d_mean_mm": float(d.mean()), "d_max_mm": float(d.max()), "sigma_mm": float(d.std()), "d_back_mean_mm": None,
            "aligned_d_mean_mm": float(d0.mean()), "geometry": geometry, "overlap": float(len(d) / len(target.vertices))}


def quality_row(nodes: FloatArray, cells: dict[str, np.ndarray]) -> dict[str, float | int]:
    """eta_mean, eta_min, #eta<0.1 and inverted elements of one FE mesh."""
    q = mesh_quality(nodes, cells)
    return {"eta_mean": float(q.eta_mean), "eta_min": float(q.eta_min), "n_eta_lt_0_1": int(q.n_eta_lt_0_1), "inverted": int(q.n_inverted)}


def _landmarks_for(subject: SubjectInput, part: PartGeometry, to_frame) -> Landmarks | None:
    pairs = [lm for lm in subject.landmarks if lm.part == part.name]
    if not pairs:
        return None
    used = np.unique(part.surface) if part.cells is not None else np.arange(len(part.nodes))
    idx = [int(used[np.argmin(np.linalg.norm(part.nodes[used] - lm.template, axis=1))]) for lm in pairs]
    return Landmarks(np.asarray(idx), to_frame(np.array([lm.subject for lm in pairs])))


def _run_group(group: GroupSpec, parts: dict[str, PartGeometry], targets: dict[str, TriangleSurface], landmarks: dict[str, Landmarks],
               start: dict[str, FloatArray], settings: Settings, complete: set[str]) -> tuple[dict[str, FloatArray], GroupResult]:
    """Correspondence establishment once, then SPFFD; the SPFFD is rerun with a stronger quality
    weight (x ``settings.quality_retry``) if it leaves an inverted element in a deformed FE part."""
    refs = [p for p in group.reference if p in targets or p in landmarks]
    names = list(dict.fromkeys([*group.source, *refs]))
    t0 = time.perf_counter()
    if not refs:
        return {n: start[n] for n in group.source}, GroupResult(group.name, [], list(group.source), 0, False, 0.0, None)
    comps = []
    for n in names:
        p = parts[n]
        is_ref = n in refs
        comps.append(Component(n, p.nodes, triangles=p.triangles, cells=p.cells,
                               target=targets.get(n) if is_ref else None, landmarks=landmarks.get(n) if is_ref else None))
    rng = np.random.default_rng(0)
    probes = {}
    for n in refs:
        if n in complete:
            used = np.unique(parts[n].surface)
            probes[n] = (TriangleMeshIndex(targets[n].vertices, targets[n].faces), np.sort(rng.choice(used, min(len(used), MONITOR_POINTS), replace=False)))

    def monitor(pos: dict[str, FloatArray]) -> dict[str, float]:
        d = [float(idx.query(pos[n][sel]).distance.mean() * 1e3) for n, (idx, sel) in probes.items()]
        return {"d_mean_max_mm": max(d) if d else float("inf")}

    sub = {n: start[n] for n in names}
    est = establish_pairs(comps, settings.establishment, start=sub)
    allx = np.concatenate(list(sub.values()))
    c, axes = principal_frame(allx)
    extent = float(np.ptp((allx - c) @ axes, axis=0).max())
    weight = settings.ffd.quality.weight if settings.ffd.quality is not None else None
    retried = False
    best = None
    for attempt in range(1 + settings.quality_retries):
        ffd = transfer(comps, est.pairs, settings.ffd_for(extent, weight), monitor=monitor,
                       stop=lambda r: r["d_mean_max_mm"] <= settings.stop_mm, start=sub)
        bad = _inverted(parts, ffd.positions, group.source) if weight is not None else 0
        if best is None or bad < best[0]:
            best = (bad, ffd)
        if weight is None or bad == 0:
            break
        weight *= settings.quality_retry
        retried = True
    ffd = best[1]
    timings = est.timings
    timings.merge(ffd.timings)
    stages: dict[str, float] = {}
    for row in timings.rows():
        stages[str(row["stage"])] = stages.get(str(row["stage"]), 0.0) + float(row["seconds"])  # type: ignore[arg-type]
    jac = min((lv.min_jacobian for lv in ffd.levels), default=None)
    info = GroupResult(group.name + (" (quality retry)" if retried else ""), refs, list(group.source), len(ffd.history), ffd.stopped,
                       time.perf_counter() - t0, jac, len(ffd.levels), {k: round(v, 3) for k, v in sorted(stages.items(), key=lambda kv: -kv[1])})
    return {n: ffd.positions[n] for n in group.source}, info


def _inverted(parts: dict[str, PartGeometry], pos: dict[str, FloatArray], names: tuple[str, ...]) -> int:
    return sum(int(mesh_quality(pos[n], parts[n].cells).n_inverted) for n in names if parts[n].cells)


def register_subject(subject: SubjectInput, options: BuildOptions | None = None) -> SubjectResult:
    """Run the pipeline up to the subject template (no files written)."""
    opts = options or BuildOptions()
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if opts.template is not None:
        template = opts.template
    else:
        from converter.template import build_template

        template = build_template(subject.template)
    parts = template_parts(template, tuple(subject.organs))
    timings["template"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    organs = subject.organs
    if subject.alignment is not None:
        units = None
        alignment = given_alignment(subject.alignment, organs, parts)
        metres = 1.0
    else:
        units = detect_units(subject.units, organs, parts, str(subject.path))
        metres = units.metres
        alignment = align_subject(organs, parts, metres)
    to_frame = alignment.subject_to_frame()
    targets = {n: TriangleSurface(to_frame.apply(o.vertices * metres), o.faces) for n, o in organs.items()}
    lm = {n: l for n, p in parts.items() if (l := _landmarks_for(subject, p, lambda x: to_frame.apply(x * metres))) is not None}
    start_tf = alignment.template_start()
    start = {n: start_tf.apply(p.nodes) for n, p in parts.items()}
    timings["alignment"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    settings = SETTINGS[opts.settings or subject.settings]
    if opts.stop_mm is not None:
        settings = replace(settings, stop_mm=opts.stop_mm)
    groups = resolve_groups(opts.groups or subject.groups or DEFAULT_GROUPS, parts)
    positions = dict(start)
    group_results = []
    for g in groups:
        complete = {n for n, o in organs.items() if o.geometry == "complete"}
        pos, info = _run_group(g, parts, targets, lm, start, settings, complete)
        positions.update(pos)
        group_results.append(info)
    timings["registration"] = time.perf_counter() - t0

    registration = {n: registration_error(positions[n], start[n], parts[n].surface, tgt, organs[n].geometry) for n, tgt in targets.items()}
    quality = {n: {"template": quality_row(p.nodes, p.cells), "subject": quality_row(positions[n], p.cells)}
               for n, p in parts.items() if p.cells}

    t0 = time.perf_counter()
    exported = {n: positions[n] for n, p in parts.items() if p.kind != "auxiliary"}
    model = transfer_template(template, {n: p for n, p in parts.items() if p.kind != "auxiliary"}, exported, subject.name)
    timings["transfer"] = time.perf_counter() - t0
    return SubjectResult(subject, template, parts, units, alignment, targets, start, positions, group_results,
                         registration, quality, model, timings)


def build_subject(toml: str | Path, out: str | Path, options: BuildOptions | None = None, report: bool = True) -> tuple[SubjectResult, Path]:
    """Load ``toml``, run the pipeline and write the model folder ``out`` (MJCF + ``report/``).

    The folder is written next to ``out`` under a temporary name and renamed at the end: on any
    error nothing is left behind (and an existing ``out`` is untouched)."""
    out = Path(out).resolve()
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} exists and is not a directory")
    t0 = time.perf_counter()
    subject = load_subject(toml)
    t_load = time.perf_counter() - t0
    result = register_subject(subject, options)
    result.timings = {"load": t_load, **result.timings}
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.build-", dir=out.parent))
    try:
        from converter.mjcf.export import write_model_folder

        t0 = time.perf_counter()
        folder = write_model_folder(result.model, staging / "model")
        result.timings["export"] = time.perf_counter() - t0
        if report:
            from converter.subject.report import write_report

            t0 = time.perf_counter()
            write_report(result, folder / "report")
            result.timings["report"] = time.perf_counter() - t0
        if out.exists():
            old = out.with_name(f".{out.name}.old-{os.getpid()}")
            out.rename(old)
            folder.rename(out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            folder.rename(out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return result, out
