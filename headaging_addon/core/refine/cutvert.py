"""The new vertices of a cut refinement (:mod:`.cut`): the order of their keys, the base edges they lie on.

A crossing is keyed by its side (vertex ids lo < hi) and its level number; a new vertex lies on a
base edge (its *carrier*, ``(a, b)`` with a < b, and its parameter from ``a``) when its side does,
or when both its side's ends lie on one base edge; else inside a face (carrier -1).
"""

from __future__ import annotations

import numpy as np


def key_order(lo, hi, level, bound):
    """``np.lexsort((level, hi, lo))`` of the keys (side lo-hi, ids below ``bound``; level), and (k,)
    whether each key in that order differs from the one before: one stable sort of one int64 key
    where the three fit in one."""
    span = int(level.max(initial=0)) + 1
    if not len(lo) or bound * bound * span >= 1 << 62:
        order = np.lexsort((level, hi, lo))
        ls, hs, ks = lo[order], hi[order], level[order]
        first = np.ones(len(order), bool)
        first[1:] = (ls[1:] != ls[:-1]) | (hs[1:] != hs[:-1]) | (ks[1:] != ks[:-1])
        return order, first
    key = (lo * bound + hi) * span + level
    order = np.argsort(key, kind="stable")
    ks = key[order]
    first = np.empty(len(order), bool)
    first[0] = True
    np.not_equal(ks[1:], ks[:-1], out=first[1:])
    return order, first


def carriers(work, lo, hi, u, src, cwlo, cwhi):
    """The base edge each new vertex (side ``lo``-``hi`` (k,), fraction ``u`` from lo, base face ``src``,
    the ends' corner weights ``cwlo``, ``cwhi`` (k, 4)) lies on: ``(carrier (k, 2) (a, b), -1 inside a
    face; cs (k,) its parameter from a; s_lo, s_hi (k,) those of the side's two ends)``."""
    n, fs = work.n, work.fs
    k = len(lo)
    carrier, cs = np.full((k, 2), -1, np.int64), np.zeros(k)
    out_lo, out_hi = np.zeros(k), np.zeros(k)
    both = (lo < n) & (hi < n)
    if both.any():
        r = np.flatnonzero(both)
        size = fs[src[r] + 1] - fs[src[r]]
        gap = (np.argmax(cwhi[r], axis=1) - np.argmax(cwlo[r], axis=1)) % size
        edge = (gap == 1) | (gap == size - 1)
        r = r[edge]
        carrier[r, 0], carrier[r, 1], cs[r] = lo[r], hi[r], u[r]
        out_hi[r] = 1.0
    new = ~both
    if new.any():
        r = np.flatnonzero(new)
        c_lo, s_lo = _on_carrier(work, lo[r])
        c_hi, s_hi = _on_carrier(work, hi[r])
        # a base end counts as on the other end's carrier when it is one of its two vertices
        for a, b, sa in ((c_lo, c_hi, s_lo), (c_hi, c_lo, s_hi)):
            base_end = a[:, 0] == -2
            ends = a[:, 1]
            at_a = base_end & (b[:, 0] == ends)
            at_b = base_end & (b[:, 1] == ends)
            a[at_a | at_b] = b[at_a | at_b]
            sa[at_a], sa[at_b] = 0.0, 1.0
        same = (c_lo[:, 0] >= 0) & np.all(c_lo == c_hi, axis=1)
        rr = r[same]
        carrier[rr] = c_lo[same]
        cs[rr] = (1.0 - u[rr]) * s_lo[same] + u[rr] * s_hi[same]
        out_lo[rr], out_hi[rr] = s_lo[same], s_hi[same]
    return carrier, cs, out_lo, out_hi


def _on_carrier(work, ids):
    """Carrier (k, 2) and parameter of vertices ``ids``: a base vertex gives (-2, id)."""
    n = work.n
    c = np.full((len(ids), 2), -1, np.int64)
    s = np.zeros(len(ids))
    base = ids < n
    c[base, 0], c[base, 1] = -2, ids[base]
    new = np.flatnonzero(~base)
    c[new] = work.carrier[ids[new] - n]
    s[new] = work.cs[ids[new] - n]
    return c, s
