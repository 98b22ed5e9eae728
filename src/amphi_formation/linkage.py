"""Virtual linkage formation (paper eqs. 3-4): link states -> target positions -> target edge vectors.

A link hangs a child joint from a parent joint. With state [α, β] (angle, length) and side φ (-1 left,
+1 right) the child sits at ``x = x' + φ β sin α``, ``y = y' - β cos α``, ``z = z' + dz``.
Links may form a tree hung from a main joint, or follow the graph edges one-to-one as the paper does
(then the link graph can have cycles, and their consistency is checked).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Link:
    """One virtual link from joint ``parent`` to joint ``child`` (robot indices, 0-based)."""

    parent: int
    child: int
    alpha: float  # rad, angle from the vertical plane (paper eq. 3)
    beta: float  # m, link length
    side: float = 1.0  # φ: -1 left link, +1 right link
    dz: float = 0.0  # m, optional depth offset of the child


def link_vector(alpha: NDArray[np.float64] | float, beta: NDArray[np.float64] | float,
                side: NDArray[np.float64] | float, dz: NDArray[np.float64] | float = 0.0) -> NDArray[np.float64]:
    """Offset child - parent of link(s), shape (..., 3), metres (eq. 4)."""
    a = np.asarray(alpha, dtype=float)
    b = np.asarray(beta, dtype=float)
    return np.stack(np.broadcast_arrays(side * b * np.sin(a), -b * np.cos(a), np.asarray(dz, dtype=float)),
                    axis=-1)


@dataclass(frozen=True)
class LinkageSolution:
    """Target positions solved from a set of links."""

    positions: NDArray[np.float64]  # (n, 3) target positions relative to the main joint, metres
    reached: NDArray[np.bool_]  # (n,) robots placed by the links
    residual: float  # max ‖p_child - p_parent - v_link‖ over all links, metres (0 for a consistent set)
    worst_cycle: tuple[int, ...]  # joints of the cycle closed by the worst link ((), if consistent)


def solve_linkage(n: int, links: Sequence[Link], main_joint: int) -> LinkageSolution:
    """Place every joint reachable through links from ``main_joint`` (at the origin).

    Links are traversed in both directions (a link is a rigid offset); links that close a cycle are
    checked instead of used, and the largest mismatch is reported as ``residual``.
    """
    adj: list[list[tuple[int, int]]] = [[] for _ in range(n)]  # (neighbour, link index)
    vectors = [link_vector(lk.alpha, lk.beta, lk.side, lk.dz) for lk in links]
    for k, lk in enumerate(links):
        adj[lk.parent].append((lk.child, k))
        adj[lk.child].append((lk.parent, k))
    pos = np.zeros((n, 3))
    reached = np.zeros(n, dtype=bool)
    via: list[int] = [-1] * n  # BFS parent joint, to name the cycle a bad link closes
    reached[main_joint] = True
    tree_links: set[int] = set()
    queue = deque([main_joint])
    while queue:
        v = queue.popleft()
        for w, k in adj[v]:
            if reached[w]:
                continue
            sign = 1.0 if links[k].parent == v else -1.0
            pos[w] = pos[v] + sign * vectors[k]
            reached[w] = True
            via[w] = v
            tree_links.add(k)
            queue.append(w)
    residual = 0.0
    worst: tuple[int, ...] = ()
    for k, lk in enumerate(links):
        if k in tree_links or not (reached[lk.parent] and reached[lk.child]):
            continue
        err = float(np.linalg.norm(pos[lk.child] - pos[lk.parent] - vectors[k]))
        if err > residual:
            residual = err
            worst = _cycle(via, lk.parent, lk.child)
    return LinkageSolution(pos, reached, residual, worst)


def _cycle(via: list[int], a: int, b: int) -> tuple[int, ...]:
    """Joints on the tree path a..b, which the link (a, b) closes into a cycle."""
    path_a = [a]
    while via[path_a[-1]] != -1:
        path_a.append(via[path_a[-1]])
    path_b = [b]
    while via[path_b[-1]] != -1:
        path_b.append(via[path_b[-1]])
    common = set(path_a) & set(path_b)
    head = [v for v in path_a if v not in common]
    tail = [v for v in path_b if v not in common]
    meet = next(v for v in path_a if v in common)
    return (*head, meet, *reversed(tail))


def target_edge_vectors(target_positions: NDArray[np.float64], heads: Sequence[int],
                        tails: Sequence[int]) -> NDArray[np.float64]:
    """e^e_l = p^e_head - p^e_tail for every edge, shape (m, 3), metres."""
    return target_positions[list(heads)] - target_positions[list(tails)]


def cycle_residual(target_edges: NDArray[np.float64], n: int, heads: Sequence[int],
                   tails: Sequence[int]) -> float:
    """Largest ‖Σ e^e‖ around any cycle of the (undirected) graph, metres.

    Equivalent to asking whether some positions p satisfy Dᵀp = e^e exactly: the least-squares misfit
    is zero iff every cycle sums to zero.
    """
    D = np.zeros((n, len(heads)))
    for l, (h, t) in enumerate(zip(heads, tails, strict=True)):
        D[h, l], D[t, l] = 1.0, -1.0
    p, *_ = np.linalg.lstsq(D.T, target_edges, rcond=None)
    return float(np.max(np.linalg.norm(D.T @ p - target_edges, axis=1))) if len(heads) else 0.0
