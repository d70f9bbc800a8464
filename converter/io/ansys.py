"""Readers for ANSYS node (``.node``) and element (``.elem``) files as used by ArtiSynth.

``.node``: one node per line, ``id x y z`` (optionally followed by the three rotation angles that
ANSYS ``NWRITE`` may add; they are ignored). Coordinates are in the **file's units** (the tongue and
face are in metres, the palate in mm): nothing is scaled. Some files are Fortran fixed width with
no blank between a number and a following negative number (``0.57E-01-0.40E-02``); the reader
splits such runs with a regex. LF, CRLF and CR line ends are accepted.

``.elem``: one element per line, 14 integer columns: 8 node ids ``I J K L M N O P`` (0 = unused),
the 5 attributes ``MAT TYPE REAL SECNUM ESYS`` and the element id. As in ArtiSynth's
``AnsysReader``, when a line does not split into 14 whitespace-separated integers the column widths
are taken from the first line (each of the first 13 fields is at most as wide as on the first line,
the 14th takes the rest). A line with 2 or 12 integers following an element line is a continuation
line of a 10-node (quadratic tet) or 20-node (quadratic hex) element; those ids are kept in
:attr:`AnsysElements.extra_nodes` but :func:`read_ansys_mesh` rejects quadratic elements.

Node ids are ANSYS ids (usually 1-based, but never assumed to be ``1..N``): :func:`read_ansys_mesh`
maps them to 0-based rows of the node file through its id column.

Element types (by the **distinct non-zero** node ids of a row, as ArtiSynth does):
8 = hex; 6 = wedge; 5 = pyramid; 4 = tet. Degenerate hexes are recognised in any of the 24
orientation-preserving relabellings of the canonical ANSYS patterns (wedge ``I J K K M N O O``,
pyramid ``I J K L M M M M``, tet ``I J K K M M M M``) and converted to frankmj's node orders
(:mod:`converter.io.volume`), keeping the orientation of the file. Rows listing the element's nodes
first and padding with zeros (``a b c d 0 0 0 0``, as in ``palate/geometry/softPalate_adjustV1.elem``)
are taken in the listed order.

Orientation in the library files (kept as stored; see :func:`converter.io.volume.reoriented`):
``tongue3d/geometry/tongue.elem`` has all 740 hexes positive; the face meshes
(``face/geometry/badinface_oop_csa_midsagittal.elem``) store all 6024 hexes clockwise (negative)
but their 318 wedges positive; ``palate/geometry/softPalate_adjustV1.elem`` has 17 of 4119 tets
inverted.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from converter.errors import FormatError
from converter.io._text import read_lines, split_numbers
from converter.io.volume import CELL_TYPES, VolumeMesh, ids_to_indices

__all__ = ["AnsysElements", "read_ansys_nodes", "read_ansys_elements", "read_ansys_mesh", "classify_element"]


@dataclass
class AnsysElements:
    """The raw content of an ANSYS ``.elem`` file.

    Attributes:
        ids: (E,) element ids (column 14), file order.
        nodes: (E, 8) ANSYS node ids ``I..P``; 0 where unused.
        attributes: (E, 5) ``MAT TYPE REAL SECNUM ESYS``.
        lines: (E,) 1-based line number of each element's first line (for error messages).
        extra_nodes: row index -> node ids read from the element's continuation line
            (quadratic elements only; empty for linear meshes).
        source: the file path.
    """

    ids: np.ndarray
    nodes: np.ndarray
    attributes: np.ndarray
    lines: np.ndarray
    extra_nodes: dict[int, np.ndarray] = field(default_factory=dict)
    source: str = ""

    def __len__(self) -> int:
        return int(len(self.ids))


# --------------------------------------------------------------------------------------------------
# nodes


def read_ansys_nodes(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read an ANSYS ``.node`` file.

    Returns:
        ``(ids, xyz)``: ``ids`` (N,) int64 node ids in file order, ``xyz`` (N, 3) float64
        coordinates in the file's units (not scaled).

    Raises:
        FormatError: a line is not ``id x y z`` (or ``id x y z a b c``), a value is non-numeric,
            NaN or infinite, an id is not an integer, ids repeat, or the file has no nodes.
    """
    lines = read_lines(path)
    ids: list[int] = []
    xyz: list[list[float]] = []
    for lineno, text in enumerate(lines, start=1):
        if not text.strip():
            continue
        vals = split_numbers(text, path, lineno, what="coordinate")
        if len(vals) not in (4, 7):
            raise FormatError(path, f"expected 'id x y z' (4 numbers), got {len(vals)}", line=lineno)
        nid = vals[0]
        if not float(nid).is_integer():
            raise FormatError(path, f"node id {nid!r} is not an integer", line=lineno)
        ids.append(int(nid))
        xyz.append(vals[1:4])
    if not ids:
        raise FormatError(path, "no nodes in file")
    id_arr = np.asarray(ids, dtype=np.int64)
    _check_unique(id_arr, path, "node", lines_of=_nonblank_line_numbers(lines))
    return id_arr, np.asarray(xyz, dtype=np.float64)


def _nonblank_line_numbers(lines: list[str]) -> np.ndarray:
    return np.asarray([i for i, t in enumerate(lines, start=1) if t.strip()], dtype=np.int64)


def _check_unique(ids: np.ndarray, path: str | Path, what: str, lines_of: np.ndarray) -> None:
    uniq, first, counts = np.unique(ids, return_index=True, return_counts=True)
    if len(uniq) == len(ids):
        return
    dup = uniq[counts > 1][0]
    rows = np.flatnonzero(ids == dup)
    raise FormatError(path, f"duplicate {what} id {int(dup)} (also on line {int(lines_of[rows[0]])})",
                      line=int(lines_of[rows[1]]))


# --------------------------------------------------------------------------------------------------
# elements


def _column_widths(first_line: str) -> list[int]:
    """Field widths as ArtiSynth computes them: leading blanks plus the digits of each field."""
    widths: list[int] = []
    off, n = 0, len(first_line)
    while off < n:
        w = 0
        while off < n and first_line[off].isspace():
            off += 1
            w += 1
        while off < n and first_line[off].isdigit():
            off += 1
            w += 1
        if w == 0:  # a non-digit, non-blank character: stop (the line is then parsed as an error)
            break
        widths.append(w)
    return widths


def _fixed_width_ints(text: str, widths: list[int]) -> list[int] | None:
    """Parse ``text`` with the first-line widths (first 13 fields bounded); None if impossible."""
    out: list[int] = []
    off, n = 0, len(text)
    while off < n:
        limit = n
        if len(out) < 13 and len(out) < len(widths):
            limit = min(n, off + widths[len(out)])
        while off < limit and text[off].isspace():
            off += 1
        if off >= limit:
            if limit == n:
                break
            return None  # an empty field
        start = off
        while off < limit and text[off].isdigit():
            off += 1
        if off == start:
            return None  # not a digit
        out.append(int(text[start:off]))
    return out


def _split_ints_or_none(text: str) -> list[int] | None:
    toks = text.split()
    if all(t.isdigit() for t in toks):
        return [int(t) for t in toks]
    return None


def read_ansys_elements(path: str | Path) -> AnsysElements:
    """Read an ANSYS ``.elem`` file (14 integer columns per element; see the module docstring).

    Node ids and element ids are returned as stored (ANSYS ids, normally 1-based).

    Raises:
        FormatError: a line does not have 14 integer columns (and is not a valid continuation line),
            holds a non-integer or negative value, element ids repeat, or the file is empty.
    """
    lines = read_lines(path)
    first = next((t for t in lines if t.strip()), None)
    if first is None:
        raise FormatError(path, "no elements in file")
    widths = _column_widths(first)
    rows: list[list[int]] = []
    line_nos: list[int] = []
    extra: dict[int, np.ndarray] = {}
    for lineno, text in enumerate(lines, start=1):
        if not text.strip():
            continue
        nums = _split_ints_or_none(text)
        if nums is None or len(nums) != 14:
            bad = next((t for t in text.split() if not t.isdigit()), None)
            if bad is not None:
                raise FormatError(path, f"invalid value {bad!r} (expected 14 non-negative integer columns)",
                                  line=lineno)
            fixed = _fixed_width_ints(text, widths)
            if fixed is not None and len(fixed) == 14:
                nums = fixed
        if nums is not None and len(nums) == 14:
            rows.append(nums)
            line_nos.append(lineno)
            continue
        assert nums is not None
        # continuation line of a quadratic element?
        if rows and len(nums) in (2, 12) and (len(rows) - 1) not in extra:
            extra[len(rows) - 1] = np.asarray(nums, dtype=np.int64)
            continue
        raise FormatError(path, f"expected 14 integer columns, got {len(nums)}", line=lineno)
    arr = np.asarray(rows, dtype=np.int64)
    ids = arr[:, 13].copy()
    lines_arr = np.asarray(line_nos, dtype=np.int64)
    _check_unique(ids, path, "element", lines_of=lines_arr)
    return AnsysElements(
        ids=ids,
        nodes=arr[:, :8].copy(),
        attributes=arr[:, 8:13].copy(),
        lines=lines_arr,
        extra_nodes=extra,
        source=str(path),
    )


# --------------------------------------------------------------------------------------------------
# classification of (degenerate) hex rows


def _hex_rotations() -> list[tuple[int, ...]]:
    """The 24 orientation-preserving relabellings of the hex corners (frankmj/ANSYS order)."""
    corners = np.array(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=float
    )
    lookup = {tuple(c): i for i, c in enumerate(corners.astype(int))}
    perms: list[tuple[int, ...]] = []
    for axes in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            r = np.zeros((3, 3))
            for i, (a, s) in enumerate(zip(axes, signs)):
                r[i, a] = s
            if np.linalg.det(r) < 0:
                continue
            rot = (corners - 0.5) @ r.T + 0.5
            perms.append(tuple(lookup[tuple(np.rint(c).astype(int))] for c in rot))
    assert len(perms) == 24
    return perms


_ROTATIONS = _hex_rotations()


def classify_element(row: np.ndarray | list[int]) -> tuple[str, tuple[int, ...]] | None:
    """Classify one 8-column ANSYS node row (ids, 0 = unused).

    Returns ``(cell_type, node_ids)`` in frankmj's node order, or ``None`` if the pattern of
    repeated / zero ids is not a supported element (see the module docstring).
    """
    r = [int(v) for v in row]
    nonzero = [v for v in r if v != 0]
    distinct = list(dict.fromkeys(nonzero))
    n = len(distinct)
    kinds = {4: "tet", 5: "pyramid", 6: "wedge", 8: "hex"}
    if n not in kinds:
        return None
    if len(nonzero) < 8:  # zero padding: nodes listed first, in element order
        if r[:n] == distinct and all(v == 0 for v in r[n:]):
            return kinds[n], tuple(distinct)
        return None
    if n == 8:
        return "hex", tuple(r)
    for perm in _ROTATIONS:
        q = [r[i] for i in perm]
        if n == 6 and q[2] == q[3] and q[6] == q[7]:
            nodes = (q[0], q[1], q[2], q[4], q[5], q[6])
            if len(set(nodes)) == 6:
                return "wedge", nodes
        elif n == 5 and q[4] == q[5] == q[6] == q[7]:
            nodes = (q[0], q[1], q[2], q[3], q[4])
            if len(set(nodes)) == 5:
                return "pyramid", nodes
        elif n == 4 and q[2] == q[3] and q[4] == q[5] == q[6] == q[7]:
            nodes = (q[0], q[1], q[2], q[4])
            if len(set(nodes)) == 4:
                return "tet", nodes
    return None


def read_ansys_mesh(node_path: str | Path, elem_path: str | Path) -> VolumeMesh:
    """Read an ANSYS ``.node`` / ``.elem`` pair into a :class:`VolumeMesh`.

    Coordinates stay in the file's units. Cells are 0-based rows of the node file (mapped through
    the node ids, which need not be ``1..N``), in frankmj's node order, file orientation kept. Within
    each cell type the cells keep their file order; ``cell_ids`` holds the ANSYS element ids.

    Raises:
        FormatError: as the two file readers, plus: an element references an unknown node id, an
            element is quadratic (10/20 nodes), or its node pattern is not a tet, pyramid, wedge or
            hex (the message gives the element's line in the ``.elem`` file).
    """
    node_ids, xyz = read_ansys_nodes(node_path)
    elems = read_ansys_elements(elem_path)
    if elems.extra_nodes:
        row = min(elems.extra_nodes)
        n = 8 + len(elems.extra_nodes[row])
        raise FormatError(elem_path, f"element {int(elems.ids[row])} is a {n}-node quadratic element; "
                          "only linear tet/pyramid/wedge/hex are supported", line=int(elems.lines[row]))
    conn = elems.nodes
    # unknown node ids (0 = unused is allowed)
    idx = ids_to_indices(conn, node_ids)
    bad = (idx < 0) & (conn != 0)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise FormatError(elem_path, f"element {int(elems.ids[r])} references unknown node id {int(conn[r, c])} "
                          f"(not in {Path(node_path).name})", line=int(elems.lines[r]))
    # fast path: rows with 8 distinct non-zero ids are hexes as stored
    srt = np.sort(conn, axis=1)
    is_hex = (srt[:, 0] > 0) & np.all(np.diff(srt, axis=1) != 0, axis=1)
    rows: dict[str, list[int]] = {k: [] for k in CELL_TYPES}
    nodes_of: dict[str, list[tuple[int, ...]]] = {k: [] for k in CELL_TYPES}
    for i in range(len(conn)):
        if is_hex[i]:
            rows["hex"].append(i)
            nodes_of["hex"].append(tuple(conn[i]))
            continue
        res = classify_element(conn[i])
        if res is None:
            pattern = " ".join(str(int(v)) for v in conn[i])
            raise FormatError(elem_path, f"element {int(elems.ids[i])}: unsupported node pattern '{pattern}' "
                              "(expected a hex, or a degenerate hex forming a wedge, pyramid or tet)",
                              line=int(elems.lines[i]))
        kind, nodes = res
        rows[kind].append(i)
        nodes_of[kind].append(nodes)
    cells: dict[str, np.ndarray] = {}
    cell_ids: dict[str, np.ndarray] = {}
    for kind in CELL_TYPES:
        if not rows[kind]:
            continue
        ids_k = np.asarray(nodes_of[kind], dtype=np.int64)
        cells[kind] = ids_to_indices(ids_k, node_ids)
        cell_ids[kind] = elems.ids[np.asarray(rows[kind])]
    return VolumeMesh(nodes=xyz, cells=cells, cell_ids=cell_ids, node_ids=node_ids,
                      source=(str(node_path), str(elem_path)))
