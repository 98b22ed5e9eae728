"""Virtual linkage: the paper's targets, and invariants of random link trees."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from amphi_formation.linkage import Link, cycle_residual, link_vector, solve_linkage, target_edge_vectors


def test_link_vector_eq4_by_hand() -> None:
    np.testing.assert_allclose(link_vector(3 * np.pi / 4, np.sqrt(2), 1.0), [1, 1, 0], atol=1e-15)
    np.testing.assert_allclose(link_vector(np.pi / 4, np.sqrt(2), -1.0), [-1, -1, 0], atol=1e-15)
    np.testing.assert_allclose(link_vector(np.pi / 2, 1.0, 1.0), [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(link_vector(0.0, 1.0, 1.0, 0.5), [0, -1, 0.5], atol=1e-15)


def test_paper_formation(paper_fig8) -> None:  # type: ignore[no-untyped-def]
    np.testing.assert_allclose(paper_fig8.target_edges(), [[1, 1, 0], [1, 0, 0], [-1, -1, 0], [0, -1, 0]],
                               atol=1e-12)
    rel = paper_fig8.target_positions() - paper_fig8.target_positions()[3]
    np.testing.assert_allclose(rel[:3, :2], [[0, -1], [-1, -2], [0, -2]], atol=1e-12)
    assert paper_fig8.linkage_residual()[0] < 1e-12


def test_inconsistent_cycle_is_found() -> None:
    links = [Link(1, 0, 3 * np.pi / 4, np.sqrt(2), 1), Link(0, 1, np.pi / 4, 1.0, -1)]  # 1.0 instead of √2
    sol = solve_linkage(2, links, 1)
    assert sol.residual > 0.4
    assert set(sol.worst_cycle) == {0, 1}


@st.composite
def trees(draw: st.DrawFn) -> tuple[int, list[Link]]:
    n = draw(st.integers(2, 10))
    angle = st.floats(-np.pi, np.pi, allow_nan=False)
    length = st.floats(0.1, 5.0, allow_nan=False)
    links = [Link(draw(st.integers(0, c - 1)), c, draw(angle), draw(length), draw(st.sampled_from([-1.0, 1.0])))
             for c in range(1, n)]
    return n, links


@given(trees(), st.data())
def test_tree_targets_are_consistent_on_any_graph(tree: tuple[int, list[Link]], data: st.DataObject) -> None:
    n, links = tree
    sol = solve_linkage(n, links, 0)
    assert sol.reached.all() and sol.residual < 1e-9
    for lk in links:  # each link's offset is reproduced exactly by the solved positions
        np.testing.assert_allclose(sol.positions[lk.child] - sol.positions[lk.parent],
                                   link_vector(lk.alpha, lk.beta, lk.side), atol=1e-9)
    pairs = [(h, t) for h in range(n) for t in range(n) if h != t]
    edges = data.draw(st.lists(st.sampled_from(pairs), min_size=1, max_size=12, unique=True))
    heads, tails = [h for h, _ in edges], [t for _, t in edges]
    e = target_edge_vectors(sol.positions, heads, tails)
    assert cycle_residual(e, n, heads, tails) < 1e-9
    # adding the same offset to every target position leaves every target edge unchanged
    np.testing.assert_allclose(target_edge_vectors(sol.positions + 3.0, heads, tails), e, atol=1e-9)
