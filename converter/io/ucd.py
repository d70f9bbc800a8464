"""Reader for AVS UCD ASCII files (``.inp``, as exported by Amira).

Layout: ``#`` comment lines, a header ``<#nodes> <#cells> <#node data> <#cell data> <#model data>``,
``#nodes`` lines ``id x y z``, then ``#cells`` lines ``id material type n1 ... nk``. Data sections
after the cells (node/cell data) are ignored. Node ids are whatever the file uses (0-based in the
ArtiSynth library); cells are mapped to 0-based rows through them.

Supported cell types and their conversion to frankmj's node order (:mod:`converter.io.volume`),
using the AVS UCD vertex order (as meshio documents it):

====== ====== ==========================================================
UCD    ours   frankmj order from the UCD list ``u``
====== ====== ==========================================================
tet    tet    ``u`` as stored (a, b, c, d) -- ArtiSynth's ``UCDReader`` does the same
pyr    pyramid ``u[1], u[2], u[3], u[4], u[0]`` (UCD lists the apex first)
prism  wedge  ``u[3], u[5], u[4], u[0], u[2], u[1]``
hex    hex    ``u[4..7], u[0..3]`` (UCD lists the top quad first)
====== ====== ==========================================================

The prism/pyr/hex permutations map a positively oriented UCD cell to a positively oriented frankmj
cell, so orientation is preserved; tets keep the stored order (AVS and TetGen disagree on tet
winding and ArtiSynth flips negative tets, so callers should check :func:`signed_volumes`).
Coordinates are in the **file's units**; nothing is scaled. Other cell types (pt, line, tri, quad)
raise :class:`FormatError`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from converter.errors import FormatError
from converter.io._text import parse_int, read_lines, split_numbers
from converter.io.volume import CELL_TYPES, VolumeMesh, ids_to_indices

__all__ = ["read_ucd", "UCD_TO_FRANKMJ"]

UCD_TO_FRANKMJ: dict[str, tuple[str, tuple[int, ...]]] = {
    "tet": ("tet", (0, 1, 2, 3)),
    "pyr": ("pyramid", (1, 2, 3, 4, 0)),
    "prism": ("wedge", (3, 5, 4, 0, 2, 1)),
    "hex": ("hex", (4, 5, 6, 7, 0, 1, 2, 3)),
}
"""UCD cell type -> (frankmj type, column permutation applied to the UCD node list)."""


def read_ucd(path: str | Path) -> VolumeMesh:
    """Read an AVS UCD ``.inp`` volume mesh into a :class:`VolumeMesh` (file units, file orientation).

    Raises:
        FormatError: bad header, too few lines, non-numeric / NaN values, an unsupported cell type,
            a cell with the wrong number of nodes, duplicate node ids, or an unknown node id.
    """
    lines = [(i, t.strip()) for i, t in enumerate(read_lines(path), start=1)]
    data = [(i, t) for i, t in lines if t and not t.startswith("#")]
    if not data:
        raise FormatError(path, "empty file (no header line)")
    hl, hb = data[0]
    head = hb.split()
    if len(head) != 5:
        raise FormatError(path, f"header must be '<#nodes> <#cells> <#node data> <#cell data> <#model data>', "
                          f"got {len(head)} values", line=hl)
    n_nodes, n_cells = (parse_int(t, path, hl, "in header") for t in head[:2])
    if len(data) < 1 + n_nodes + n_cells:
        last = data[-1][0]
        raise FormatError(path, f"header announces {n_nodes} nodes and {n_cells} cells, file ends early",
                          line=last)
    node_ids = np.empty(n_nodes, dtype=np.int64)
    xyz = np.empty((n_nodes, 3), dtype=np.float64)
    node_lines = data[1 : 1 + n_nodes]
    for k, (lineno, text) in enumerate(node_lines):
        toks = text.split()
        if len(toks) != 4:
            raise FormatError(path, f"expected node line 'id x y z', got {len(toks)} values", line=lineno)
        node_ids[k] = parse_int(toks[0], path, lineno, "node id")
        xyz[k] = split_numbers(" ".join(toks[1:]), path, lineno, what="coordinate")
    uniq, counts = np.unique(node_ids, return_counts=True)
    if (counts > 1).any():
        dup = int(uniq[counts > 1][0])
        lineno = node_lines[int(np.flatnonzero(node_ids == dup)[1])][0]
        raise FormatError(path, f"duplicate node id {dup}", line=lineno)

    rows: dict[str, list[list[int]]] = {k: [] for k in CELL_TYPES}
    ids: dict[str, list[int]] = {k: [] for k in CELL_TYPES}
    lines_of: dict[str, list[int]] = {k: [] for k in CELL_TYPES}
    for lineno, text in data[1 + n_nodes : 1 + n_nodes + n_cells]:
        toks = text.split()
        if len(toks) < 3:
            raise FormatError(path, f"expected cell line 'id material type nodes...', got {len(toks)} values",
                              line=lineno)
        cid = parse_int(toks[0], path, lineno, "cell id")
        parse_int(toks[1], path, lineno, "material id")
        ctype = toks[2].lower()
        if ctype not in UCD_TO_FRANKMJ:
            raise FormatError(path, f"unsupported cell type {toks[2]!r} (supported: {', '.join(UCD_TO_FRANKMJ)})",
                              line=lineno)
        kind, perm = UCD_TO_FRANKMJ[ctype]
        if len(toks) - 3 != len(perm):
            raise FormatError(path, f"cell type {ctype!r} needs {len(perm)} nodes, got {len(toks) - 3}", line=lineno)
        u = [parse_int(t, path, lineno, "node id") for t in toks[3:]]
        rows[kind].append([u[p] for p in perm])
        ids[kind].append(cid)
        lines_of[kind].append(lineno)

    cells: dict[str, np.ndarray] = {}
    cell_ids: dict[str, np.ndarray] = {}
    for kind in CELL_TYPES:
        if not rows[kind]:
            continue
        conn_ids = np.asarray(rows[kind], dtype=np.int64)
        conn = ids_to_indices(conn_ids, node_ids)
        if (conn < 0).any():
            r, c = np.argwhere(conn < 0)[0]
            raise FormatError(path, f"cell {ids[kind][r]} references unknown node id {int(conn_ids[r, c])}",
                              line=lines_of[kind][r])
        cells[kind] = conn
        cell_ids[kind] = np.asarray(ids[kind], dtype=np.int64)
    return VolumeMesh(nodes=xyz, cells=cells, cell_ids=cell_ids, node_ids=node_ids, source=(str(path),))
