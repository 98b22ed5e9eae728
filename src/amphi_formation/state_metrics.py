"""The metrics of the ground-truth states (docs/design.md §9), taken block by block so that a run need not keep
its trajectory: the edge errors (final, RMS, RMS of the last quarter) and the minimum pairwise distance.

``StateStream`` is fed the states p_0..p_K one at a time (the batch engine at scale: (N+1, n, 3) float64 for 10,000
robots and 6000 samples would be 1.4 GB) or as one array (``metrics.summarize``); either way it works through the
same blocks of ``BLOCK`` states, so both give the same bits. Memory: one block of states and a few (m,) sums.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from amphi_formation.control import norm3

if TYPE_CHECKING:
    from amphi_formation.metrics import TargetChange

BLOCK = 256  # states per block: the unit of every sum (and of the buffer a streamed run keeps)
MIN_DISTANCE_TREE_ABOVE = 64  # robots: above this, the minimum distance searches candidate pairs with a k-d tree
PAIR_BLOCK_ELEMENTS = 1 << 18  # (samples × candidate pairs) evaluated at once by the k-d tree search
DISPLACEMENT_BLOCK_ELEMENTS = 1 << 16  # (samples × robots) of a sub-block's displacement taken at once


@dataclass(frozen=True)
class StateSummary:
    """What the metrics need of the states: per edge (m,) metres, and the closest approach."""

    final_error: NDArray[np.float64]  # ‖Δe_l‖ at the last state
    rms_error: NDArray[np.float64]  # RMS over every state
    rms_tail_error: NDArray[np.float64]  # RMS over states k ≥ ⌊3 K'/4⌋ (K' states in all)
    min_distance: float  # m, over every pair and state
    min_sample: int  # the state index of it
    min_pair: tuple[int, int]  # robot indices (a < b); ties: lowest a, then earliest state, then lowest b


class StateStream:
    """Accumulates the state metrics of ``states`` states (K' = N + 1) of a run with these edges and target changes
    (``changes`` may grow while the run goes on: a block is worked through only once a later state arrives, so the
    change at a state's sample is known by then)."""

    def __init__(self, states: int, heads: Sequence[int], tails: Sequence[int], changes: Sequence[TargetChange]
                 ) -> None:
        self.states, self.changes = states, changes
        self._heads, self._tails = list(heads), list(tails)
        m = len(self._heads)
        self._tail_from = (3 * states) // 4
        self._sumsq, self._tail_sumsq, self._final = np.zeros(m), np.zeros(m), np.full(m, np.nan)
        self._buffer: NDArray[np.float64] | None = None
        self._filled = 0  # states in the buffer
        self._next = 0  # index of the next state to take
        self._closest: ClosestPair | None = None

    def add(self, p: NDArray[np.float64]) -> None:
        """The next state (n, 3), metres."""
        if self._buffer is None:
            self._buffer = np.empty((min(BLOCK, self.states), *p.shape))
        if self._filled == len(self._buffer):
            self._work(self._buffer, self._next - self._filled)
            self._filled = 0
        self._buffer[self._filled] = p
        self._filled += 1
        self._next += 1

    def add_block(self, positions: NDArray[np.float64]) -> None:
        """Every state at once (K', n, 3) (nothing added before)."""
        for a in range(0, positions.shape[0], BLOCK):
            self._work(positions[a:a + BLOCK], a)
        self._next = positions.shape[0]

    def result(self) -> StateSummary:
        if self._buffer is not None and self._filled:
            self._work(self._buffer[:self._filled], self._next - self._filled)
            self._filled = 0
        count = max(self._next, 1)
        tail = max(self._next - self._tail_from, 1)
        closest = self._closest or ClosestPair(1)
        return StateSummary(self._final.copy(), np.sqrt(self._sumsq / count), np.sqrt(self._tail_sumsq / tail),
                            closest.best, closest.key[1], (closest.key[0], closest.key[2]))

    def _work(self, seg: NDArray[np.float64], first: int) -> None:
        """States first..first+L-1 (``seg`` (L, n, 3))."""
        from amphi_formation.metrics import edge_error_norms

        err = edge_error_norms(seg, self._heads, self._tails, self.changes, first=first)  # (L, m)
        self._final = err[-1].copy()  # the last block worked through holds the last state
        sq = np.multiply(err, err, out=err)  # in place: (L, m) is 20 MB a block at 10,000 robots
        self._sumsq += sq.sum(axis=0)
        if first + len(seg) > self._tail_from:
            self._tail_sumsq += sq[max(0, self._tail_from - first):].sum(axis=0)
        if self._closest is None:
            self._closest = ClosestPair(seg.shape[1])
        self._closest.add(seg, first)


class ClosestPair:
    """The running minimum pairwise distance over blocks of states, exact; key = (a, state, b) for the tie-break."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.best = np.inf
        self.key = (0, 0, 1)
        self._bound: float | None = None  # k-d tree path: a distance that occurs (≥ the minimum)
        self._length = 64

    def _offer(self, d: float, key: tuple[int, int, int]) -> None:
        if d < self.best or (d == self.best and key < self.key):
            self.best, self.key = d, key

    def add(self, seg: NDArray[np.float64], first: int) -> None:
        if self.n < 2:
            return
        if self.n > MIN_DISTANCE_TREE_ABOVE:
            self._add_tree(seg, first)
            return
        for a in range(self.n - 1):
            d = norm3(seg[:, a + 1:] - seg[:, a:a + 1])  # (L, n-a-1)
            k, b = divmod(int(np.argmin(d)), d.shape[1])  # the earliest, then lowest b, of this block's minimum
            self._offer(float(d[k, b]), (a, first + k, a + 1 + b))

    def _add_tree(self, seg: NDArray[np.float64], first: int) -> None:
        """Samples in sub-blocks over which no robot moves more than ``disp`` from its place at the sub-block's first
        sample: a pair closer than the best distance U found so far is then within U + 2 disp at that first
        sample, so a k-d tree query there lists every candidate, and only those are evaluated."""
        from scipy.spatial import cKDTree  # scipy only for large fleets (a quarter second to import)

        if self._bound is None:
            p0 = seg[0]
            _, near = cKDTree(p0).query(p0, k=2)
            self._bound = float(norm3(p0[near[:, 1]] - p0).min())
        k0, length = 0, self._length
        while k0 < len(seg):
            part = seg[k0:k0 + length]
            disp = _max_displacement(part)
            if length > 1 and disp > max(0.25 * self._bound, 0.05):  # keeps the candidate radius near the bound
                length //= 2
                continue
            pairs = cKDTree(part[0]).query_pairs((self._bound + 2.0 * disp) * (1.0 + 1e-9) + 1e-12,
                                                 output_type="ndarray")
            if len(pairs) * len(part) > PAIR_BLOCK_ELEMENTS and length > 1:
                length //= 2
                continue
            if len(pairs):
                d = norm3(part[:, pairs[:, 1]] - part[:, pairs[:, 0]])  # (L, Q): p_b - p_a, as all-pairs does
                low = float(d.min())
                if low <= self.best:
                    ks, qs = np.nonzero(d == low)
                    key = min(zip(pairs[qs, 0].tolist(), (ks + first + k0).tolist(), pairs[qs, 1].tolist(),
                                  strict=True))
                    self._offer(low, key)
                    self._bound = min(self._bound, low)
            k0 += len(part)
            length = min(2 * length, 1024)
        self._length = length


def _max_displacement(part: NDArray[np.float64]) -> float:
    """max over states k and robots of ‖p_k - p_0‖ (m) of ``part`` (L, n, 3), a few states at a time: the whole
    difference of a block is 61 MB at 10,000 robots (with norm3's temporaries it was 156 MB of the run's peak); the
    maximum of the same elementwise norms is the same number."""
    step = max(1, DISPLACEMENT_BLOCK_ELEMENTS // max(part.shape[1], 1))
    return max(float(norm3(part[a:a + step] - part[0]).max()) for a in range(0, len(part), step))
