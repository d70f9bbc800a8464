"""Property-based fuzzing of the user-file readers: whatever the input, the result is a valid value
or a one-line :class:`InputError` / :class:`FormatError` naming the file - never another exception.

Targets: the forward and inverse scenario readers, ``subject.toml`` and ``motion.toml`` (random TOML text, and random
tables built from the real key names, near-misses and random values), the surface reader (random
bytes as OBJ/STL/PLY, random OBJ text) and the surface repair (random vertex and triangle arrays).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from converter.errors import FormatError, InputError
from converter.inverse.scenario import load_inverse_scenario
from converter.io.surface import SurfaceMesh, read_surface
from converter.motion import MotionSequence, load_motion
from converter.sim.scenario import Scenario, load_scenario
from converter.subject.manifest import SubjectInput, load_subject
from converter.subject.repair import edge_counts, repair_surface

FUZZ = settings(max_examples=100, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
"""Modest and deterministic (the same examples every run); 1500-2000 examples per target passed once (while writing them)."""

TABLES = ("scenario", "protocol", "activations", "targets", "tracking", "subject", "organs", "landmarks", "alignment",
          "registration", "protocl", "activation", "motion", "frames", "surfaces", "volumes", "tracks")
KEYS = ("name", "template", "absent", "settle", "ramp_end", "end", "GGM", "bi_ad", "source", "targets", "tongue", "jaw",
        "weights", "dorsum", "clearance", "hold", "wm", "wa", "reuse", "controls", "bilateral", "units", "surface",
        "library", "labels", "label", "geometry", "overlap_mm", "file", "matrix", "settings", "groups", "reference",
        "allow_outside", "setle", "surfce", "hyoid", "times", "rate", "count", "first", "pattern", "files", "organs",
        "optional", "ignore")
WORDS = ("jaw_hyoid", "jaw_hyoid_tongue", "frank", "forward", "file", "palate", "contact", "settled", "complete", "partial",
         "mm", "auto", "fast", "jaw.obj", "t.npz", "../jaw.obj", "/etc/passwd", "link.obj", "", "GGM", "jaw",
         "{frame}.obj", "t.csv")

scalars = st.one_of(
    st.sampled_from(WORDS), st.text(max_size=12), st.booleans(), st.integers(-10**6, 10**6),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0, 1, 0.5, -1, 35, 1e9, 0.05]),
)
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                     st.dictionaries(st.sampled_from(KEYS), inner, max_size=3)),
                      max_leaves=8)
documents = st.dictionaries(
    st.one_of(st.sampled_from(TABLES), st.sampled_from(KEYS)),
    st.one_of(st.dictionaries(st.one_of(st.sampled_from(KEYS), st.sampled_from(("jaw", "hyoid", "tongue", "spleen"))),
                              values, max_size=5), values),
    max_size=6,
)


def toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{toml_value(k)} = {toml_value(x)}" for k, x in v.items()) + "}"  # type: ignore[union-attr]


def to_toml(doc: dict) -> str:
    """Top-level scalars first, then one [table] per dict (its dict values as [table.sub])."""
    lines = [f"{toml_value(k)} = {toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"[{toml_value(k)}]")
            lines += [f"{toml_value(sk)} = {toml_value(sv)}" for sk, sv in v.items()]
    return "\n".join(lines) + "\n"


VALID: dict[str, dict] = {
    "scenario": {"scenario": {"name": "s", "template": "jaw_hyoid", "absent": ["SteH"]},
                 "protocol": {"settle": 0.01, "ramp_end": 0.03, "end": 0.05}, "activations": {"bi_ad": 0.1, "SteH": 0.2}},
    "inverse": {"scenario": {"name": "s", "template": "jaw_hyoid"}, "protocol": {"settle": 0.01, "ramp_end": 0.03, "end": 0.05},
                "targets": {"source": "palate", "tongue": {"dorsum": 3}, "jaw": ["marker_ltmj"], "weights": {"jaw": 2.0},
                            "clearance": "contact", "hold": "initial", "rise_start": 0.01, "rise_end": 0.04},
                "tracking": {"controls": ["bi_ad"], "bilateral": True, "wm": 1.0, "wa": 0.001, "reuse": 2,
                             "derivative": "fd", "presolve": False, "end": 0.05}},
    "subject": {"allow_outside": False, "subject": {"name": "x", "units": "mm", "template": ["jaw_hyoid"]},
                "organs": {"jaw": {"surface": "jaw.obj", "geometry": "partial", "overlap_mm": 5.0},
                           "hyoid": {"surface": "link.obj"}},
                "alignment": {"matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]},
                "registration": {"settings": "fast", "groups": [{"name": "g", "reference": ["jaw"], "source": ["jaw"]}]}},
    "motion": {"allow_outside": False, "motion": {"name": "m", "units": "mm"}, "frames": {"times": [0.0, 0.1], "first": 0},
               "surfaces": {"files": {"hyoid": ["jaw.obj", "link.obj"]}}, "organs": {"hyoid": {"optional": True}},
               "tracks": {"file": "t.csv", "organ": "hyoid"}},
}
"""A valid file per reader (``hyoid`` reads a link leaving the folder: refused unless allow_outside; the
tetrahedron, 50 mm, has a hyoid's size)."""

mutations = st.lists(st.tuples(st.integers(0, 10**6), st.sampled_from(["replace", "delete", "rename", "add"]), values,
                               st.one_of(st.sampled_from(KEYS), st.text(max_size=6))), max_size=4)


def mutate(doc: dict, ops: list) -> dict:
    """``doc`` (deep-copied) with each op applied at one of its key paths (chosen by the op's number)."""
    doc = json.loads(json.dumps(doc))
    for pick, op, value, key in ops:
        paths = []

        def walk(d: dict, prefix: tuple) -> None:
            for k, v in d.items():
                paths.append((d, k))
                if isinstance(v, dict):
                    walk(v, (*prefix, k))

        walk(doc, ())
        if not paths:
            doc[key] = value
            continue
        table, k = paths[pick % len(paths)]
        if op == "replace":
            table[k] = value
        elif op == "delete":
            del table[k]
        elif op == "rename" and key not in table:
            table[key] = table.pop(k)
        elif isinstance(table[k], dict):
            table[k][key] = value
        else:
            table[key] = value
    return doc


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    """A folder with a valid jaw mesh, a targets file and a symlink leaving the folder."""
    root = tmp_path_factory.mktemp("fuzz")
    inner = root / "in"
    inner.mkdir()
    v = np.array([[0, 0, 0], [50, 0, 0], [0, 50, 0], [0, 0, 50]], float)
    f = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    text = "".join(f"v {a} {b} {c}\n" for a, b, c in v) + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f)
    (inner / "jaw.obj").write_text(text)
    (root / "jaw.obj").write_text(text)
    (inner / "link.obj").symlink_to("../jaw.obj")
    (inner / "t.csv").write_text("id,frame,x,y,z\n1,0,0,0,1\n1,1,0,0,2\n")
    np.savez(inner / "t.npz", time=np.array([0.0, 0.1]), positions=np.zeros((2, 1, 3)), names=np.array(["marker_ltmj"]))
    return inner


READERS = {"scenario": (load_scenario, Scenario), "inverse": (load_inverse_scenario, object),
           "subject": (load_subject, SubjectInput), "motion": (load_motion, MotionSequence)}


def check_reader(path: Path, reader: str) -> None:
    load, kind = READERS[reader]
    try:
        result = load(path)
    except (InputError, FormatError) as exc:
        msg = str(exc)
        assert "\n" not in msg and msg, msg
        assert msg.startswith(str(path)) or str(path.parent) in msg or path.name in msg, msg
    else:
        assert isinstance(result, kind)


@pytest.mark.parametrize("reader", sorted(READERS))
@FUZZ
@given(doc=documents)
def test_random_tables(folder, reader, doc):
    path = folder / f"{reader}.toml"
    path.write_text(to_toml(doc), encoding="utf-8")
    check_reader(path, reader)


def test_the_valid_files_are_valid(folder):
    """The mutation fuzzing's starting points are read as valid (the link only with allow_outside)."""
    assert isinstance(load_scenario(write(folder, "scenario", VALID["scenario"])), Scenario)
    assert load_inverse_scenario(write(folder, "inverse", VALID["inverse"])).config.reuse == 2
    with pytest.raises(InputError, match="outside the file's folder"):
        load_subject(write(folder, "subject", VALID["subject"]))
    assert set(load_subject(write(folder, "subject", {**VALID["subject"], "allow_outside": True})).organs) == {"jaw", "hyoid"}
    with pytest.raises(InputError, match="outside the file's folder"):
        load_motion(write(folder, "motion", VALID["motion"]))
    motion = load_motion(write(folder, "motion", {**VALID["motion"], "allow_outside": True}))
    assert motion.tracks is not None and motion.tracks.mask.all() and len(motion.frames) == 2


def write(folder: Path, reader: str, doc: dict) -> Path:
    path = folder / f"{reader}_mutated.toml"
    path.write_text(to_toml(doc), encoding="utf-8")
    return path


@pytest.mark.parametrize("reader", sorted(READERS))
@FUZZ
@given(ops=mutations)
def test_mutated_valid_files(folder, reader, ops):
    check_reader(write(folder, reader, mutate(VALID[reader], ops)), reader)


@pytest.mark.parametrize("reader", sorted(READERS))
@FUZZ
@given(text=st.one_of(st.text(max_size=200), st.binary(max_size=200).map(lambda b: b.decode("latin-1"))))
def test_random_text(folder, reader, text):
    path = folder / f"{reader}_text.toml"
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    check_reader(path, reader)


def check_mesh(path: Path) -> None:
    try:
        mesh = read_surface(path)
    except FormatError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(str(path))
    else:
        assert isinstance(mesh, SurfaceMesh) and len(mesh.vertices) and len(mesh.faces)
        assert np.isfinite(mesh.vertices).all()
        assert 0 <= mesh.faces.min() and mesh.faces.max() < len(mesh.vertices)


@FUZZ
@given(data=st.binary(max_size=600), suffix=st.sampled_from([".obj", ".stl", ".ply"]))
def test_random_bytes_as_meshes(tmp_path, data, suffix):
    path = tmp_path / f"mesh{suffix}"
    path.write_bytes(data)
    check_mesh(path)


number = st.one_of(st.floats(-1e3, 1e3).map(repr), st.sampled_from(["nan", "inf", "1e400", "x", "-0", "1d3"]))
index = st.one_of(st.integers(-6, 8).map(str), st.sampled_from(["0", "1/1", "2//3", "3/4/5", "a", "-1"]))
obj_lines = st.one_of(
    st.tuples(st.just("v"), st.lists(number, min_size=0, max_size=7)).map(lambda t: " ".join([t[0], *t[1]])),
    st.tuples(st.just("f"), st.lists(index, min_size=0, max_size=6)).map(lambda t: " ".join([t[0], *t[1]])),
    st.sampled_from(["# c", "vn 0 0 1", "vt 0 0", "g x", "usemtl m", "", "o thing"]),
    st.text(max_size=15),
)
ply_header = st.sampled_from([
    "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
    "element face 1\nproperty list uchar int vertex_indices\nend_header\n",
    "solid s\nfacet normal 0 0 1\nouter loop\n",
])


@FUZZ
@given(lines=st.lists(obj_lines, max_size=25))
def test_random_obj_text(tmp_path, lines):
    path = tmp_path / "mesh.obj"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8", errors="surrogatepass")
    check_mesh(path)


@FUZZ
@given(head=ply_header, body=st.lists(st.lists(number, min_size=1, max_size=4).map(" ".join), max_size=8))
def test_random_ply_and_stl_text(tmp_path, head, body):
    path = tmp_path / ("mesh.ply" if head.startswith("ply") else "mesh.stl")
    path.write_text(head + "\n".join(body) + "\n")
    check_mesh(path)


@FUZZ
@given(n=st.integers(0, 12), seed=st.integers(0, 2**32 - 1), nf=st.integers(0, 30), repeat=st.booleans())
def test_repair_of_random_triangle_soups(n, seed, nf, repeat):
    rng = np.random.default_rng(seed)
    v = rng.integers(-2, 3, size=(n, 3)).astype(float)  # a coarse grid: coincident and collinear points happen
    f = rng.integers(-1, max(n, 1) + 1, size=(nf, 3))
    if repeat and nf:
        f = np.vstack([f, f[:1], f[:1]])
    try:
        fixed = repair_surface(v, f, "soup.obj", "jaw", complete=bool(seed % 2))
    except FormatError as exc:
        assert str(exc).startswith("soup.obj: ") and "\n" not in str(exc)
    else:
        assert len(fixed.faces) and np.isfinite(fixed.vertices).all()
        assert fixed.faces.min() >= 0 and fixed.faces.max() < len(fixed.vertices)
        _, counts, _ = edge_counts(fixed.faces)
        assert counts.max() <= 2  # manifold edges only
        assert all("\n" not in s for s in (*fixed.notes, *fixed.warnings))
