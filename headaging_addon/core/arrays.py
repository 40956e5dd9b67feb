"""Integer-array helpers of the core: index ranges, row gathers, sets of ids as sorted arrays.

Meshes here are handled through arrays of vertex, face and corner ids; a set of ids is a sorted
int64 array without repeats. These functions give what ``np.isin``, ``np.unique`` and
``np.setdiff1d`` give on such arrays, without their sorts (through a table over the ids' range
when it is compact), on the few thousand ids that local mesh work meets.
"""

from __future__ import annotations

import numpy as np


def ranges(lo, counts):
    """``concatenate([arange(l, l + c) for l, c in zip(lo, counts)])``, vectorised (int64)."""
    counts = np.asarray(counts, dtype=np.int64)
    lo = np.asarray(lo, dtype=np.int64)
    if len(counts) and counts.min() == counts.max():  # one count (quads only, say): fewer passes
        c = int(counts[0])
        out = np.empty((len(lo), c), np.int64)
        for k in range(c):
            out[:, k] = lo + k
        return out.reshape(-1)
    offset = np.arange(int(counts.sum()), dtype=np.int64) - np.repeat(np.cumsum(counts) - counts, counts)
    return np.repeat(lo, counts) + offset


def sorted_places(pool, x):
    """Where the ints ``x`` would sit in the sorted array ``pool`` and whether they are there:
    ``(pos (t,) int64, hit (t,) bool)`` with ``pool[pos[hit]] == x[hit]`` (pos clipped to the last
    entry; for an empty pool every ``hit`` is False)."""
    if not len(pool):
        return np.zeros(len(x), np.int64), np.zeros(len(x), bool)
    pos = np.minimum(np.searchsorted(pool, x), len(pool) - 1)
    return pos, np.take(pool, pos) == x


def in_sorted(a, b):
    """(t,) bool: which entries of the ints ``a`` are in the sorted array ``b`` (``np.isin(a, b)``,
    without its sorts): through a table over ``b``'s range when that is compact, else a binary search."""
    if not len(b) or not len(a):
        return np.zeros(len(a), bool)
    if b[-1] - b[0] < 32 * len(b) + 1024:  # a compact range: membership through a table
        inside = (a >= b[0]) & (a <= b[-1])
        table = np.zeros(b[-1] - b[0] + 1, bool)
        table[b - b[0]] = True
        inside[inside] = table[a[inside] - b[0]]
        return inside
    return sorted_places(b, a)[1]


def not_in_sorted(a, b):
    """The entries of ``a`` not in the sorted array ``b``, in their order (for a distinct ``a``:
    ``np.setdiff1d(a, b, assume_unique=True)``, without its sort)."""
    if not len(b) or not len(a):
        return a
    return a[~in_sorted(a, b)]


def count_not_in(a, b):
    """How many entries of the ints ``a`` are not in the sorted array ``b``."""
    return int(len(a) - np.count_nonzero(in_sorted(a, b)))


def merge_sorted(a, b):
    """The sorted union of the sorted, disjoint ``a`` and ``b`` (numpy's stable sort finds the two runs)."""
    return np.sort(np.concatenate([a, b]), kind="stable")


def sorted_distinct(a):
    """``np.unique(a)`` for an ``a`` that is sorted already."""
    if len(a) < 2:
        return a.copy()
    keep = np.empty(len(a), bool)
    keep[0] = True
    np.not_equal(a[1:], a[:-1], out=keep[1:])
    return a[keep]


def _compact(a):
    """The smallest value of ``a`` and the span of its values, when that span is small enough
    for a table over it (else None)."""
    if not len(a):
        return None
    lo, hi = a.min(), a.max()
    return (lo, hi - lo + 1) if hi - lo < 32 * len(a) + 1024 else None


def sorted_unique(a):
    """``np.unique(a)`` for a 1-D integer ``a``: through a table of the values present when their
    range is compact, else numpy's stable sort (timsort; faster than the default sort on the
    partly ordered few thousand ids met here)."""
    compact = _compact(a)
    if compact is None:
        return sorted_distinct(np.sort(a, kind="stable"))
    lo, span = compact
    present = np.zeros(span, bool)
    present[a - lo] = True
    return np.flatnonzero(present) + lo


def unique_inverse(a):
    """``np.unique(a, return_inverse=True)`` for a 1-D integer ``a`` (through a stable argsort,
    several times faster than numpy's default sort on a few thousand int64 in numpy 1.26; through
    a table of the values present when their range is compact)."""
    compact = _compact(a)
    if compact is not None:
        lo, span = compact
        present = np.zeros(span, bool)
        present[a - lo] = True
        return np.flatnonzero(present) + lo, np.cumsum(present)[a - lo] - 1
    perm = np.argsort(a, kind="stable")
    s = a[perm]
    first = np.empty(len(a), bool)
    first[:1] = True
    np.not_equal(s[1:], s[:-1], out=first[1:])
    inverse = np.empty(len(a), np.int64)
    inverse[perm] = np.cumsum(first) - 1
    return s[first], inverse


def lexsort_unit(x, key):
    """``np.lexsort((x, key))`` for int ``key`` (k,) and floats ``x`` (k,) in [0, 1] (up to rounding):
    two stable sorts of nearly sorted arrays (the keys, then each key's rank plus half its ``x``)
    instead of numpy's lexsort, several times slower on the few thousand rows met here. Where
    rounding leaves two rows of one key out of ``x`` order, numpy's lexsort runs instead."""
    if len(x) < 2 or x.min() < -0.25 or x.max() > 1.25:
        return np.lexsort((x, key))
    first = np.argsort(key, kind="stable")
    step = np.diff(key[first]) != 0
    rank = np.concatenate([[0], np.cumsum(step)])  # (each key's values lie in [rank, rank + 1/2])
    order = first[np.argsort(rank + 0.5 * x[first], kind="stable")]
    xs = x[order]
    if not np.all(step | (xs[1:] >= xs[:-1])):  # (a row's place only moves within its key's run)
        return np.lexsort((x, key))
    return order


def places_in(pool, values):
    """``np.searchsorted(pool, values)`` for ``values`` all drawn from the sorted distinct int ``pool``:
    through a table over the pool's range when that is compact (no binary search), else searchsorted."""
    if len(pool) and pool[-1] - pool[0] < 32 * len(pool) + 1024:
        table = np.empty(pool[-1] - pool[0] + 1, np.int64)
        table[pool - pool[0]] = np.arange(len(pool))
        return table[values - pool[0]]
    return np.searchsorted(pool, values)


def rows(A, idx):
    """``A[idx]`` for an (m, ...) array: the same rows, through ``np.take`` (several times faster
    than fancy indexing of rows in numpy 1.26)."""
    return np.take(A, idx, axis=0)


def unique_ints(keys, bound):
    """``np.unique`` of non-negative int64 ``keys`` below ``bound``, sorted in int32 when they fit
    (a quarter faster on the few thousand keys of a wrinkle's neighbourhood); int64 result."""
    if bound <= np.iinfo(np.int32).max:
        return np.unique(keys.astype(np.int32)).astype(np.int64)
    return np.unique(keys)


#: rows per matrix-vector product in :func:`dot_rows` (a multiple of 4: the kernel's blocks)
DOT_CHUNK = 2048


def dot_rows(D, t):
    """(k,) dot products of the rows of ``D`` (k, 3) with ``t`` (3,), as ``D @ t`` bit for bit, taken
    ``DOT_CHUNK`` rows at a time. OpenBLAS runs a product of more than 9216 elements on its threads,
    which then spin on a core long after it; below that it runs on the caller's thread, with the same
    kernel on every row."""
    if len(D) <= DOT_CHUNK:
        return D @ t
    return np.concatenate([D[i : i + DOT_CHUNK] @ t for i in range(0, len(D), DOT_CHUNK)])
