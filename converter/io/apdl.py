"""Readers for the ANSYS APDL macros that define the tongue and face muscles.

Only the tiny subset of APDL these macros use is understood:

* ``!`` starts a comment; lines starting with ``*`` or ``/`` (``*DIM``, ``/NOPR``...) are ignored;
  LF, CRLF and CR line ends and Latin-1 comments are accepted.
* Assignments ``NAME = value`` and ``NAME(i[,j[,k]]) = value`` (integer subscripts), parsed by
  :func:`parse_assignments`, the one parser shared by all three readers.
* In ``CreateMuscles.mac``: ``ESEL,S,ELEM,,a[,b[,inc]]`` (new selection), ``ESEL,A,...`` (add),
  ``ESEL,U,...`` (remove), ``ESEL,NONE`` (empty) and ``CM,NAME,ELEM`` (store the selection as
  component NAME). ``CMGRP`` lines are ignored.

Index bases: the macros use ANSYS ids (1-based). :func:`read_muscle_elements` and
:func:`read_fibers` return **0-based** indices (id - 1, except ``id_map``); :func:`read_face_muscles`
returns the **marker ids as stored** (ANSYS ids of the marker ``.node`` file).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from converter.errors import FormatError
from converter.io._text import read_lines, strip_comment

__all__ = [
    "ApdlAssignment",
    "parse_assignments",
    "read_muscle_elements",
    "read_fibers",
    "read_face_muscles",
]

_ASSIGN_RE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(?:\(([^()]*)\))?\s*=\s*(.*?)\s*$")


@dataclass(frozen=True)
class ApdlAssignment:
    """One APDL assignment ``NAME(indices) = value``.

    Attributes:
        name: the variable name, upper-cased (APDL names are case-insensitive).
        indices: the integer subscripts, as written (1-based); ``()`` for a scalar.
        value: the right-hand side with the comment removed (quotes kept).
        line: 1-based line number.
    """

    name: str
    indices: tuple[int, ...]
    value: str
    line: int

    def int_value(self, path: str | Path) -> int:
        """The value as an integer; :class:`FormatError` otherwise."""
        v = self.value.strip()
        if not re.fullmatch(r"[-+]?\d+", v):
            raise FormatError(path, f"{self.name}{self._subscript()} = {v!r}: expected an integer", line=self.line)
        return int(v)

    def str_value(self) -> str:
        """The value with surrounding single or double quotes removed."""
        v = self.value.strip()
        if len(v) >= 2 and v[0] == v[-1] and v[0] in "'\"":
            return v[1:-1]
        return v

    def _subscript(self) -> str:
        return "(" + ",".join(map(str, self.indices)) + ")" if self.indices else ""


def _statements(path: str | Path) -> list[tuple[int, str]]:
    """Non-empty, comment-free lines that are not ``*`` / ``/`` commands."""
    out = []
    for lineno, text in enumerate(read_lines(path), start=1):
        body = strip_comment(text, "!").strip()
        if not body or body[0] in "*/":
            continue
        out.append((lineno, body))
    return out


def parse_assignments(path: str | Path) -> list[ApdlAssignment]:
    """All assignments of an APDL macro, in file order.

    Raises:
        FormatError: a subscript is not an integer.
    """
    out: list[ApdlAssignment] = []
    for lineno, body in _statements(path):
        m = _ASSIGN_RE.match(body)
        if not m:
            continue
        name, subs, value = m.group(1).upper(), m.group(2), m.group(3)
        indices: tuple[int, ...] = ()
        if subs is not None:
            parts = [s.strip() for s in subs.split(",")]
            if not all(re.fullmatch(r"\d+", s) for s in parts):
                raise FormatError(path, f"{name}({subs}): subscripts must be positive integers", line=lineno)
            indices = tuple(int(s) for s in parts)
        out.append(ApdlAssignment(name, indices, value, lineno))
    return out


# --------------------------------------------------------------------------------------------------
# CreateMuscles.mac


def _esel_ids(path: str | Path, lineno: int, fields: list[str]) -> list[int]:
    # fields: ESEL, S|A|U, ELEM, '', a[, b[, inc]]
    if len(fields) < 5 or fields[2].strip().upper() != "ELEM":
        raise FormatError(path, "only 'ESEL,S|A|U,ELEM,,a[,b[,inc]]' and 'ESEL,NONE' are supported", line=lineno)
    nums = [f.strip() for f in fields[4:]]
    while nums and nums[-1] == "":
        nums.pop()
    if not 1 <= len(nums) <= 3 or not all(re.fullmatch(r"\d+", s) for s in nums):
        got = ",".join(fields[4:])
        raise FormatError(path, f"ESEL range must be 'a[,b[,inc]]' with positive integers, got {got!r}",
                          line=lineno)
    a = int(nums[0])
    b = int(nums[1]) if len(nums) > 1 else a
    inc = int(nums[2]) if len(nums) > 2 else 1
    if inc <= 0 or b < a:
        raise FormatError(path, f"empty or invalid ESEL range {a},{b},{inc}", line=lineno)
    return list(range(a, b + 1, inc))


def read_muscle_elements(path: str | Path, max_id: int | None = None) -> dict[str, np.ndarray]:
    """Read ``CreateMuscles.mac``: bundle name -> **0-based** element indices (element id - 1).

    Bundles come in ``muscleName(i)`` order (i = 1, 2, ...); if the macro has no ``muscleName``
    assignments, every ``CM,NAME,ELEM`` component is returned in file order. Each bundle's indices
    are in macro order (the order of the ``ESEL`` lines); an element may belong to several bundles.

    Args:
        path: the macro.
        max_id: if given, an element id above it is an error (the tongue has 740 elements).

    Raises:
        FormatError: unsupported ``ESEL`` form, ``ESEL,A``/``U`` before any ``ESEL,S``, a bundle
            named in ``muscleName`` without a ``CM`` block, ``nb_muscles`` different from the number
            of names, an element id above ``max_id``.
    """
    assigns = parse_assignments(path)
    names: dict[int, tuple[str, int]] = {}
    nb_muscles: ApdlAssignment | None = None
    for a in assigns:
        if a.name == "MUSCLENAME" and len(a.indices) == 1:
            names[a.indices[0]] = (a.str_value(), a.line)
        elif a.name == "NB_MUSCLES" and not a.indices:
            nb_muscles = a
    if nb_muscles is not None and names and nb_muscles.int_value(path) != len(names):
        raise FormatError(path, f"nb_muscles = {nb_muscles.int_value(path)} but {len(names)} muscleName entries",
                          line=nb_muscles.line)
    if names and sorted(names) != list(range(1, len(names) + 1)):
        raise FormatError(path, f"muscleName subscripts are not 1..{len(names)}")

    components: dict[str, list[int]] = {}
    selection: list[int] | None = None
    for lineno, body in _statements(path):
        fields = body.split(",")
        cmd = fields[0].strip().upper()
        if cmd == "ESEL":
            mode = fields[1].strip().upper() if len(fields) > 1 else ""
            if mode == "NONE":
                selection = []
                continue
            ids = _esel_ids(path, lineno, fields)
            if max_id is not None and ids[-1] > max_id:
                bad = next(i for i in ids if i > max_id)
                raise FormatError(path, f"element id {bad} is above the mesh's {max_id} elements", line=lineno)
            if mode == "S":
                selection = list(ids)
            elif mode in ("A", "U"):
                if selection is None:
                    raise FormatError(path, f"ESEL,{mode} before any ESEL,S", line=lineno)
                if mode == "A":
                    selection.extend(ids)
                else:
                    drop = set(ids)
                    selection = [i for i in selection if i not in drop]
            else:
                raise FormatError(path, f"unsupported ESEL mode {mode!r} (supported: S, A, U, NONE)", line=lineno)
        elif cmd == "CM":
            if len(fields) < 3 or fields[2].strip().upper() != "ELEM":
                raise FormatError(path, "expected 'CM,NAME,ELEM'", line=lineno)
            if selection is None:
                raise FormatError(path, "CM before any ESEL", line=lineno)
            components[fields[1].strip()] = list(selection)
    if not names:
        return {k: np.asarray(v, dtype=np.int64) - 1 for k, v in components.items()}
    out: dict[str, np.ndarray] = {}
    for i in sorted(names):
        name, lineno = names[i]
        if name not in components:
            raise FormatError(path, f"muscle {name!r} (muscleName({i})) has no 'CM,{name},ELEM' block", line=lineno)
        out[name] = np.asarray(components[name], dtype=np.int64) - 1
    return out


# --------------------------------------------------------------------------------------------------
# fibre arrays shared by Fibers.mac and the face macro


_Table = dict[tuple[int, ...], tuple[int, int]]


def _fibre_tables(path: str | Path, assigns: list[ApdlAssignment], layout: str) -> tuple[_Table, _Table, _Table]:
    """Collect NB_FIBERS, NB_NODES_FIBER and FIBER, keyed (muscle), (muscle, fibre), (muscle, fibre, node).

    ``layout`` is ``"node,fibre,muscle"`` (tongue ``Fibers.mac``) or ``"muscle,fibre,node"`` (face).
    Values are ``(value, line)``.
    """
    nb_fibers: _Table = {}
    nb_nodes: _Table = {}
    fiber: _Table = {}
    tongue = layout == "node,fibre,muscle"
    for a in assigns:
        if a.name == "NB_FIBERS":
            if len(a.indices) != 1:
                raise FormatError(path, "NB_FIBERS needs one subscript (muscle)", line=a.line)
            nb_fibers[(a.indices[0],)] = (a.int_value(path), a.line)
        elif a.name == "NB_NODES_FIBER":
            if len(a.indices) != 2:
                raise FormatError(path, "NB_NODES_FIBER needs two subscripts", line=a.line)
            f, m = a.indices if tongue else a.indices[::-1]
            nb_nodes[(m, f)] = (a.int_value(path), a.line)
        elif a.name == "FIBER":
            if len(a.indices) != 3:
                raise FormatError(path, "FIBER needs three subscripts", line=a.line)
            n, f, m = a.indices if tongue else a.indices[::-1]
            fiber[(m, f, n)] = (a.int_value(path), a.line)
    return nb_fibers, nb_nodes, fiber


def _chains(
    path: str | Path,
    muscle: int,
    nb_fibers: _Table,
    nb_nodes: _Table,
    fiber: _Table,
) -> list[list[int]]:
    """The node-id chains of one muscle (1-based muscle index), validated."""
    if (muscle,) not in nb_fibers:
        return []
    count, line = nb_fibers[(muscle,)]
    chains: list[list[int]] = []
    for f in range(1, count + 1):
        if (muscle, f) not in nb_nodes:
            raise FormatError(path, f"NB_FIBERS({muscle}) = {count} but the node count of fibre {f} is not given",
                              line=line)
        k, kline = nb_nodes[(muscle, f)]
        if k < 2:
            raise FormatError(path, f"fibre {f} of muscle {muscle} has {k} node(s); a fibre needs at least 2",
                              line=kline)
        chain = []
        for n in range(1, k + 1):
            if (muscle, f, n) not in fiber:
                raise FormatError(path, f"fibre {f} of muscle {muscle} should have {k} nodes but node {n} "
                                  "is not defined", line=kline)
            chain.append(fiber[(muscle, f, n)][0])
        chains.append(chain)
    return chains


def read_fibers(
    path: str | Path, bundle_names: Sequence[str], id_map: Mapping[int, int] | None = None
) -> dict[str, list[np.ndarray]]:
    """Read the tongue's ``Fibers.mac``: bundle name -> list of fascicles (0-based node-index chains).

    Array layout: ``FIBER(n, f, m) = node id`` (n-th node of fibre f of muscle m),
    ``NB_NODES_FIBER(f, m)``, ``NB_FIBERS(m)``, all 1-based; muscle m is ``bundle_names[m - 1]``
    (pass the names from :func:`read_muscle_elements`). Node ids become indices ``id - 1``, except
    ids in ``id_map``, which map to ``id_map[id]``: the tongue needs ``{4037: 947, 4042: 946}``
    (its two styloid points, appended after the 946 nodes of ``tongue.node``). ``FIBER`` entries
    beyond ``NB_NODES_FIBER`` are ignored, as ArtiSynth does. Bundles without ``NB_FIBERS`` get an
    empty list.

    Raises:
        FormatError: a muscle index outside ``1..len(bundle_names)``, a missing node count or node,
            a fibre with fewer than 2 nodes, a non-integer value.
    """
    assigns = parse_assignments(path)
    nb_fibers, nb_nodes, fiber = _fibre_tables(path, assigns, "node,fibre,muscle")
    for (m,), (_, line) in nb_fibers.items():
        if not 1 <= m <= len(bundle_names):
            raise FormatError(path, f"NB_FIBERS({m}): muscle index outside 1..{len(bundle_names)} "
                              f"(the {len(bundle_names)} bundle names given)", line=line)
    mapping = dict(id_map or {})
    out: dict[str, list[np.ndarray]] = {}
    for m, name in enumerate(bundle_names, start=1):
        chains = _chains(path, m, nb_fibers, nb_nodes, fiber)
        out[name] = [np.asarray([mapping.get(i, i - 1) for i in c], dtype=np.int64) for c in chains]
    return out


def read_face_muscles(path: str | Path) -> dict[str, list[np.ndarray]]:
    """Read the face muscle macro (``face/geometry/face_muscles_topology_flynn.mac``).

    Array layout (reversed with respect to ``Fibers.mac``): ``FIBER(m, f, k) = marker id`` (k-th
    point of fibre f of muscle m), ``NB_NODES_FIBER(m, f)``, ``NB_FIBERS(m)``, all 1-based.

    Returns:
        muscle name -> list of fibres, each an int64 array of **marker ids as stored** (the ANSYS
        ids of the marker file, e.g. ``face_muscles_CH_with_LLS.node``, ids 114011..134228), in
        muscle-index order. Names come from ``ACTIV(m) = NAME`` (the flynn macro: DAO, BUC, DLI, MENT,
        MAS, OOM, OOP, LLSAN, LAO, RIS, ZYG, LLS), ``"muscle<m>"`` where absent. To get 0-based rows of
        the marker file use ``converter.io.volume.ids_to_indices(fibre, marker_ids)``; ids missing
        from the marker file (all of MAS) map to -1, and ArtiSynth skips the segments touching them.

    Raises:
        FormatError: missing node counts or nodes, fibres with fewer than 2 points, non-integer
            values, or ``nb_muscles`` smaller than a muscle index used.
    """
    assigns = parse_assignments(path)
    nb_fibers, nb_nodes, fiber = _fibre_tables(path, assigns, "muscle,fibre,node")
    names = {a.indices[0]: a.str_value() for a in assigns if a.name == "ACTIV" and len(a.indices) == 1}
    nb = next((a for a in assigns if a.name == "NB_MUSCLES" and not a.indices), None)
    muscles = sorted({m for (m,) in nb_fibers} | set(names))
    if nb is not None:
        n_declared = nb.int_value(path)
        if muscles and muscles[-1] > n_declared:
            raise FormatError(path, f"muscle index {muscles[-1]} is above nb_muscles = {n_declared}", line=nb.line)
        muscles = list(range(1, n_declared + 1))
    out: dict[str, list[np.ndarray]] = {}
    for m in muscles:
        name = names.get(m, f"muscle{m}")
        if name in out:
            raise FormatError(path, f"muscle name {name!r} is used twice")
        out[name] = [np.asarray(c, dtype=np.int64) for c in _chains(path, m, nb_fibers, nb_nodes, fiber)]
    return out
