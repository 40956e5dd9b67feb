"""Exact crossings of a row level on straight segments, for the row field of :mod:`.rows`.

The row field (:class:`.rows.LineField`) at a point ``X`` comes from one piece of the line: the
segment holding the closest point, with that point inside the segment (the distance to the
segment's infinite line), at one of its ends (the distance to that point), or beyond an end of
the line (the offset across the end's tangent). On a segment ``X(u) = A + u D`` of the mesh,
within one piece, the field is

- inside a segment or at a point: ``sign(m . p(u)) |p(u)|`` with ``p(u) = p0 + u p1`` the offset
  from the line (the tangent projected out inside a segment) and ``m = N x t`` the side
  direction; ``|p(u)| = |c|`` is a quadratic in ``u``, and where ``m . p(u)`` (linear in ``u``)
  changes sign the field jumps from ``-|p|`` to ``|p|`` (a level within the jump crosses there);
- beyond an end: ``lat . (X(u) - foot)``, linear in ``u``.

So a level's crossing is solved in closed form on the piece found at the current guess; the
field is evaluated there again, and a crossing whose piece gives the same fraction back is found
(two evaluations of the field for most crossings, against seven for the regula falsi of
:meth:`..refine.cut.CutWork._root`, which takes the rest). Units: those of the positions.
"""

from __future__ import annotations

import numpy as np

#: pieces tried per crossing (after the first, on the few crossings whose piece changed)
PIECES = 4
#: a crossing whose piece gives back its fraction within this is found
SETTLE = 1e-12


def line_roots(field, A, D, c, u):
    """Fractions where ``field`` (a :class:`.rows.LineField`) reaches the levels ``c`` (k,) on the
    segments ``A + u D`` (A, D (k, 3)), starting from the fractions ``u`` (k,) (the linear guesses):
    ``(u (k,), f (k,), found (k,) bool)``, ``f`` the field minus the level at the found fractions
    (0 up to rounding, or the size of a jump of the field crossed there)."""
    k = len(u)
    u = np.array(u, dtype=np.float64)
    f, found = np.full(k, np.nan), np.zeros(k, bool)
    track = field.line.tracker()  # the first two rounds: all rows, moving a little
    X = A + u[:, None] * D
    _, parts = field.evaluate(X, track(X))
    u = _piece_roots(field, A, D, c, u, *parts)
    rows = np.flatnonzero(np.isfinite(u))
    key = _piece_key(parts)[rows]
    for it in range(PIECES):
        X = A + u[:, None] * D if len(rows) == k else A[rows] + u[rows, None] * D[rows]
        value, parts = field.evaluate(X, track(X) if it == 0 else None)
        now = _piece_key(parts)
        same = now == key  # the same piece: the same fraction again, found
        f[rows[same]], found[rows[same]] = value[same] - c[rows[same]], True
        r, parts = rows[~same], tuple(x[~same] for x in parts)
        new = _piece_roots(field, A[r], D[r], c[r], u[r], *parts)
        settled = np.abs(new - u[r]) <= SETTLE  # another piece, the same fraction (a tie)
        f[r[settled]], found[r[settled]] = value[~same][settled] - c[r[settled]], True
        go = ~settled & np.isfinite(new)
        u[r[go]] = new[go]
        rows, key = r[go], now[~same][go]
        if not len(rows):
            break
    return u, f, found


def _piece_key(parts):
    """(k,) one integer per piece (segment, where on it, side normal, beyond an end)."""
    s, ub, end, seg = parts
    where = np.where(ub <= 0.0, 0, np.where(ub >= 1.0, 2, 1)) + 3 * end
    return (s * 6 + where) * (np.max(seg, initial=0) + 1) + seg


def _piece_roots(field, A, D, c, u, s, ub, end, seg):
    """Per row, the crossing of level ``c`` on ``A + u D`` within the piece ``(s, ub, end, seg)``
    (:meth:`.rows.LineField.evaluate`) nearest to ``u`` in [0, 1]; nan where that piece has none."""
    line = field.line
    t = np.take(line._tangent, s, axis=0)
    m = np.cross(np.take(field.seg_normal, seg, axis=0), t)
    inner = (ub > 0.0) & (ub < 1.0) & ~end
    foot = np.take(line.P, s, axis=0) + np.where(inner, 0.0, ub)[:, None] * np.take(line.seg, s, axis=0)
    p0, p1 = A - foot, D
    if inner.any():  # inside a segment: the offset across its line
        p0 = p0 - np.where(inner, np.einsum("ij,ij->i", p0, t), 0.0)[:, None] * t
        p1 = p1 - np.where(inner, np.einsum("ij,ij->i", p1, t), 0.0)[:, None] * t
    out = _nearest_crossing(p0, p1, m, c, u)
    if end.any():
        lat = m[end] / np.maximum(np.linalg.norm(m[end], axis=1), 1e-300)[:, None]
        g0, g1 = np.einsum("ij,ij->i", lat, p0[end]), np.einsum("ij,ij->i", lat, p1[end])
        with np.errstate(divide="ignore", invalid="ignore"):
            out[end] = (c[end] - g0) / g1
    return np.where((out >= 0.0) & (out <= 1.0), out, np.nan)


def _nearest_crossing(p0, p1, m, c, u):
    """Of the crossings of ``sign(m . p) |p|`` with ``c`` along ``p = p0 + x p1`` (x in [0, 1]):
    the roots of ``|p| = |c|`` on the side of ``c``'s sign and the side change (where the jump
    spans ``c``), the one nearest to ``u``; nan where there is none."""
    a = np.einsum("ij,ij->i", p1, p1)
    b = 2.0 * np.einsum("ij,ij->i", p0, p1)
    r0 = np.sqrt(np.einsum("ij,ij->i", p0, p0))
    e = (r0 - np.abs(c)) * (r0 + np.abs(c))
    s0, s1 = np.einsum("ij,ij->i", m, p0), np.einsum("ij,ij->i", m, p1)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # out of [0, 1]: dropped below
        disc = b * b - 4.0 * a * e
        q = -0.5 * (b + np.copysign(np.sqrt(np.maximum(disc, 0.0)), b))
        cands = [np.where(disc >= 0.0, q / a, np.nan), np.where(disc >= 0.0, e / q, np.nan)]
        cands[0] = np.where(a > 0.0, cands[0], -e / b)  # |p|^2 linear in x: one root
        flip = -s0 / s1
    cands = [np.where((c == 0.0) | ((s0 + x * s1 >= 0.0) == (c > 0.0)), x, np.nan) for x in cands]
    pf = p0 + np.nan_to_num(flip)[:, None] * p1
    jump = np.sqrt(np.einsum("ij,ij->i", pf, pf)) >= np.abs(c)
    cands.append(np.where(jump, flip, np.nan))
    X = np.stack(cands, axis=1)
    X[~((X >= 0.0) & (X <= 1.0))] = np.nan
    gap = np.where(np.isnan(X), np.inf, np.abs(X - u[:, None]))
    pick = np.argmin(gap, axis=1)
    return X[np.arange(len(u)), pick]
