"""The order of the flex vertex bodies, which is the order MuJoCo factorises the step in.

MuJoCo's dofs follow the depth-first order of the body tree, and under ``integrator="discrete"`` with
the Newton solver MuJoCo 4.1 solves the smooth step ``(M + S) qacc = f`` and the Newton Hessian by a
sparse Cholesky factorisation **in that dof order**, with no fill-reducing reordering of its own
(changelog 4.1.0 item 13; ``mujoco4-flex-notes.md``, last appendix). A soft part's node bodies in
node-file order fill in badly: on jaw-hyoid-tongue a step took 82-89 ms in file order and ~20 ms
in a minimum-degree order, and on the full template the file order exhausted MuJoCo's arena
(``mjWARN_CNSTRFULL``) with the Newton solve unconverged at any iteration cap.

This module computes the order from the **coupling graph** of the free flex vertices (the ones that
are node bodies; vertices on a bone or on the world have no dofs of their own): an edge for every
pair of free vertices in one flex element, in one FE-FE ``connect`` equality, or at the two ends of
one tendon segment. A fill-reducing ordering (AMD, from SuiteSparse as shipped with ``cvxopt``; or
SuperLU's multiple minimum degree) of that graph gives an *elimination* order. MuJoCo eliminates
from the last dof to the first (the reverse-order ``L'DL`` of its tree factorisation), so the node
bodies are placed in the **reverse** of the elimination order (``direction="reversed"``): the
vertex eliminated first is the last body. The rigid bodies (jaw, hyoid), which couple to many
vertices and so belong at the end of elimination, stay first in the tree. Both directions and both
algorithms are measured in ``benchmarks/forward.py --orders``.

The fill of each order is reported as the number of non-zeros of the Cholesky factor of the node
graph (one scalar per vertex; the dof matrix has 3x3 blocks), counted with a symbolic
factorisation of the node graph, so ``model.json`` can show what the order bought.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

OrderMethod = Literal["amd", "mmd", "file"]
Direction = Literal["reversed", "elimination"]
ORDER_METHODS: tuple[str, ...] = ("amd", "mmd", "file")
DIRECTIONS: tuple[str, ...] = ("reversed", "elimination")


@dataclass(frozen=True)
class VertexOrder:
    """Where each free vertex goes in the body tree, and what the order costs in fill.

    ``body_order[k]`` is the graph index of the k-th node body; ``factor_nnz`` and
    ``factor_nnz_file_order`` count the non-zeros of the node graph's Cholesky factor in the
    chosen elimination order and in node-file order.
    """

    method: str
    direction: str
    body_order: np.ndarray
    factor_nnz: int
    factor_nnz_file_order: int

    def summary(self) -> dict:
        """The figures ``model.json`` records (the order itself is the body order of the model)."""
        return {"method": self.method, "direction": self.direction, "vertices": int(len(self.body_order)),
                "node_graph_factor_nnz": self.factor_nnz,
                "node_graph_factor_nnz_file_order": self.factor_nnz_file_order}


def coupling_graph(n: int, blocks: Iterable[np.ndarray]) -> sp.csr_matrix:
    """Symmetric 0/1 adjacency (n, n) joining every pair of vertices within each group; ``blocks``
    holds (groups, k) arrays of groups of k vertex indices (elements, equality or tendon pairs);
    indices < 0 are skipped (vertices that are not node bodies)."""
    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    for block in blocks:
        g = np.asarray(block, np.int64)
        if g.size == 0:
            continue
        k = g.shape[1]
        a, b = np.repeat(g, k, axis=1).ravel(), np.tile(g, (1, k)).ravel()  # every ordered pair
        keep = (a >= 0) & (b >= 0) & (a != b)
        rows.append(a[keep])
        cols.append(b[keep])
    r = np.concatenate(rows) if rows else np.zeros(0, np.int64)
    c = np.concatenate(cols) if cols else np.zeros(0, np.int64)
    adj = sp.coo_matrix((np.ones(len(r)), (r, c)), shape=(n, n)).tocsr()
    adj.data[:] = 1.0
    return adj


def elimination_order(adj: sp.spmatrix, method: OrderMethod) -> np.ndarray:
    """A fill-reducing elimination order of the graph ``adj`` (``"file"``: the identity)."""
    n = adj.shape[0]
    if method == "file" or n < 2:
        return np.arange(n)
    spd = _spd_pattern(adj)
    if method == "amd":
        import cvxopt
        import cvxopt.amd

        low = sp.tril(spd).tocoo()
        A = cvxopt.spmatrix(low.data.tolist(), low.row.tolist(), low.col.tolist(), (n, n))
        return np.asarray(cvxopt.amd.order(A, "L"), np.int64).ravel()
    if method == "mmd":  # SuperLU's perm_c maps a column to its position: the inverse of the order
        return np.argsort(splu(spd.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                               options={"SymmetricMode": True}).perm_c).astype(np.int64)
    raise ValueError(f"unknown ordering method {method!r}; choose from {ORDER_METHODS}")


def factor_nnz(adj: sp.spmatrix, order: np.ndarray) -> int:
    """Non-zeros of the Cholesky factor L (diagonal included) of the graph's SPD matrix eliminated in
    ``order``: SuperLU in its natural column order on the permuted matrix, without pivoting, whose L
    then has the Cholesky factor's pattern."""
    n = adj.shape[0]
    if n == 0:
        return 0
    P = _spd_pattern(adj)[order][:, order].tocsc()
    lu = splu(P, permc_spec="NATURAL", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    return int(lu.L.nnz)


def vertex_order(adj: sp.spmatrix, method: OrderMethod = "amd",
                 direction: Direction = "reversed") -> VertexOrder:
    """The node-body order of a coupling graph (see the module docstring); ``"file"`` keeps the
    graph's own order whatever the direction."""
    if direction not in DIRECTIONS:
        raise ValueError(f"unknown direction {direction!r}; choose from {DIRECTIONS}")
    elim = elimination_order(adj, method)
    if sorted(elim.tolist()) != list(range(adj.shape[0])):
        raise RuntimeError(f"{method} ordering is not a permutation")
    body = elim[::-1].copy() if direction == "reversed" and method != "file" else elim
    return VertexOrder(method, direction, body, factor_nnz(adj, elim),
                       factor_nnz(adj, np.arange(adj.shape[0])))


def _spd_pattern(adj: sp.spmatrix) -> sp.csr_matrix:
    """A diagonally dominant SPD matrix with the graph's pattern (for the orderings' inputs)."""
    a = sp.csr_matrix(adj, dtype=float)
    degree = np.asarray(abs(a).sum(axis=1)).ravel()
    return (sp.diags(degree + 1.0) - a * 0.5).tocsr()
