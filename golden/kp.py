"""Golden Kp block: extremum, location refinement, contrast and edge checks (III-A, III-B, IV-C3).

Bit-exact specification of what ``hdl.kp`` computes from the DoG images of each octave.

Extremum (26 neighbours). A DoG pixel ``(x, y)`` of scale ``s`` in ``1..dog_count-2`` is a candidate
when it lies at least ``kp_border`` pixels from every edge, ``|D| >= extremum_threshold_lsb`` (the
config's threshold in grey levels, in DoG LSBs) and ``D`` is
greater than all 26 neighbours in the 3x3x3 block (or, with signed DoG, smaller than all of them).
Ties: with ``extremum_tiebreak`` (default) ``D`` may *equal* the neighbours that come before it in
(scale, row, column) order and must strictly exceed the later ones, so a plateau of equal 5-bit values
yields exactly one candidate (its last point) instead of none; without it every comparison is strict.
(5-bit DoG ties constantly: the strict test loses most blobs and halves repeatability, see
docs/design.md "Deviations from the paper".)
With the paper's unsigned 5-bit DoG only maxima exist (Fig. 5). The scales of one (x, y) are tested
in parallel, as the paper's Extreme module does.

Refinement (eq. 4). At the current point ``(px, py, ps)`` the derivatives are exact integers:
``g' = 2 * (D(+1) - D(-1))`` per axis (= 4 dD/dl) and ``H' = 4 * H`` (``4 (D(+1) + D(-1) - 2 D)`` on
the diagonal, the 4-point difference ``D(++) - D(+-) - D(-+) + D(--)`` off it), so the offset
``w = -H^-1 g = -H'^-1 g'`` needs no rounding until one division: with the adjugate ``A`` of ``H'``,
``off_q = trunc((-A g')_i * 2**8 / det H')`` (Q.8, rounded toward zero, as a sequential signed
divider does). For 5-bit DoG every intermediate (|H'| <= 248, ``det`` < 2**27, ``A g'`` < 2**27) fits
the paper's 20.8 fixed-point word. ``det H' == 0`` rejects. With ``T = refine_threshold_fx`` (the
paper's 0.5 = 128 plus ``refine_margin``; 192 = 0.75 by default): if every ``|off_q| < T`` the point is
kept; otherwise it moves one step (``sign(off)``) along every axis whose offset reaches ``T`` and is
solved again. It is rejected when it would need more than ``max_moves`` moves (the paper's "more than
three consecutive corrections"), when it reaches the border (``kp_border``, or scale 0 / dog_count-1)
or when it leaves the rows Kp buffers (more than ``window_rows`` rows away from the candidate's row).

Contrast (eq. 5). ``xi_q = D*2**8 + ((g' . off_q) >> 3)`` (Q.8; ``>>`` is floor). Rejected when
``|xi_q| < contrast_threshold_fx``.

Edge (eq. 6-7). With ``tr = H'xx + H'yy`` and ``det = H'xx H'yy - H'xy^2`` (the factor 4 cancels):
kept when ``det > 0`` and ``tr^2 * r < (r+1)^2 * det``.

``cfg.refine = False`` skips eq. 4 (offsets 0); ``cfg.stability = False`` skips eq. 5-7 (Fig. 2).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .config import SiftConfig
from .features import FEATURE_DTYPE

__all__ = ["candidates", "refine", "detect_octave", "detect", "KpStats", "REASONS"]

#: Outcome codes of a candidate, in the order the checks run.
REASONS = ("accepted", "singular", "moves", "border", "window", "contrast", "edge")


@dataclass
class KpStats:
    """What happened to the DoG words and candidates of one octave (for cycle accounting)."""
    words: int = 0
    border: int = 0
    noncandidate: int = 0
    candidate_words: int = 0
    quick: int = 0        # non-candidates rejected from the centre's own scale values (Kp's PRE state)
    outcomes: dict = field(default_factory=lambda: {r: 0 for r in REASONS})
    solves: list = field(default_factory=list)   # number of eq. 4 solves per candidate


def _interior_mask(h, w, b):
    m = np.zeros((h, w), dtype=bool)
    m[b:h - b, b:w - b] = True
    return m


def _own_pixel_scale_test(d: np.ndarray, cfg: SiftConfig) -> np.ndarray:
    """(dog_count-2, H, W): the part of the extremum test that compares D_s only with D_(s-1) and
    D_(s+1) of the same pixel (a necessary condition; Kp checks it first, from one word)."""
    d = d.astype(np.int32)
    c, lo, hi = d[1:-1], d[:-2], d[2:]
    mx = ((c >= lo) if cfg.extremum_tiebreak else (c > lo)) & (c > hi)
    mn = ((c <= lo) if cfg.extremum_tiebreak else (c < lo)) & (c < hi)
    ok = (mx | mn) if cfg.dog_signed else mx
    return ok & (np.abs(c) >= cfg.extremum_threshold_lsb)


def candidates(d: np.ndarray, cfg: SiftConfig):
    """Candidates of one octave's DoG stack ``d`` (dog_count, H, W): arrays ``(s, y, x)`` sorted by
    (y, x, s)."""
    n, h, w = d.shape
    d = d.astype(np.int32)
    mid = d[1:n - 1, 1:h - 1, 1:w - 1]
    gt = np.ones(mid.shape, dtype=bool)
    lt = np.ones(mid.shape, dtype=bool)
    for ds in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                if ds == dy == dx == 0:
                    continue
                nb = d[1 + ds:n - 1 + ds, 1 + dy:h - 1 + dy, 1 + dx:w - 1 + dx]
                if cfg.extremum_tiebreak and (ds, dy, dx) < (0, 0, 0):
                    gt &= mid >= nb
                    lt &= mid <= nb
                else:
                    gt &= mid > nb
                    lt &= mid < nb
    ext = gt | lt if cfg.dog_signed else gt
    ext &= np.abs(mid) >= cfg.extremum_threshold_lsb
    full = np.zeros(d.shape, dtype=bool)
    full[1:n - 1, 1:h - 1, 1:w - 1] = ext
    full &= _interior_mask(h, w, cfg.kp_border)[None]
    s, y, x = np.nonzero(full)
    order = np.lexsort((s, x, y))
    return s[order], y[order], x[order]


def _derivatives(d, s, y, x):
    """Integer ``g'`` (n, 3) and ``H'`` (n, 3, 3) at points, axis order (x, y, s)."""
    def at(ds, dy, dx):
        return d[s + ds, y + dy, x + dx].astype(np.int64)
    c = at(0, 0, 0)
    g = np.stack([2 * (at(0, 0, 1) - at(0, 0, -1)),
                  2 * (at(0, 1, 0) - at(0, -1, 0)),
                  2 * (at(1, 0, 0) - at(-1, 0, 0))], axis=-1)
    hxx = 4 * (at(0, 0, 1) + at(0, 0, -1) - 2 * c)
    hyy = 4 * (at(0, 1, 0) + at(0, -1, 0) - 2 * c)
    hss = 4 * (at(1, 0, 0) + at(-1, 0, 0) - 2 * c)
    hxy = at(0, 1, 1) - at(0, -1, 1) - at(0, 1, -1) + at(0, -1, -1)
    hxs = at(1, 0, 1) - at(-1, 0, 1) - at(1, 0, -1) + at(-1, 0, -1)
    hys = at(1, 1, 0) - at(-1, 1, 0) - at(1, -1, 0) + at(-1, -1, 0)
    hm = np.stack([np.stack([hxx, hxy, hxs], -1),
                   np.stack([hxy, hyy, hys], -1),
                   np.stack([hxs, hys, hss], -1)], axis=-2)
    return c, g, hm


def _solve(g, hm, frac):
    """``(off_q (n,3), det (n,))``: Q.frac offsets of eq. 4 by adjugate and one truncating division."""
    a, b, c = hm[:, 0, 0], hm[:, 0, 1], hm[:, 0, 2]
    e, f, i = hm[:, 1, 1], hm[:, 1, 2], hm[:, 2, 2]
    # H' is symmetric: its adjugate is symmetric too.
    A00, A01, A02 = e * i - f * f, c * f - b * i, b * f - c * e
    A11, A12, A22 = a * i - c * c, b * c - a * f, a * e - b * b
    det = a * A00 + b * A01 + c * A02
    adj = np.stack([np.stack([A00, A01, A02], -1), np.stack([A01, A11, A12], -1),
                    np.stack([A02, A12, A22], -1)], -2)
    num = -np.einsum("nij,nj->ni", adj, g) << frac
    den = det[:, None]
    safe = np.where(den == 0, 1, den)
    q = np.abs(num) // np.abs(safe)
    return np.where((num < 0) != (safe < 0), -q, q), det, num


def refine(d: np.ndarray, s, y, x, cfg: SiftConfig, xy_moves: bool = False):
    """Run eq. 4-7 on candidates; returns ``(features, reasons, solves)`` (features of the kept ones).
    With ``xy_moves``, also each candidate's number of moves made that changed x or y (a step refused by
    the border or window test is not made): what Kp's cycle model needs, not part of the result."""
    n_dog, h, w = d.shape
    b = cfg.kp_border
    frac = cfg.kp_frac_bits
    half = cfg.refine_threshold_fx      # 2**(frac-1) + refine_margin: 0.75 by default, the paper's 0.5 at 0
    n = len(s)
    px, py, ps = x.astype(np.int64), y.astype(np.int64), s.astype(np.int64)
    cy = py.copy()
    moves = np.zeros(n, np.int64)
    xy = np.zeros(n, np.int64)
    solves = np.zeros(n, np.int64)
    reason = np.full(n, -1, np.int64)          # -1 = still refining
    off = np.zeros((n, 3), np.int64)
    R = {r: k for k, r in enumerate(REASONS)}
    if not cfg.refine:
        reason[:] = R["accepted"]
    active = np.nonzero(reason < 0)[0]
    while len(active):
        _, g, hm = _derivatives(d, ps[active], py[active], px[active])
        o, det, _ = _solve(g, hm, frac)
        solves[active] += 1
        sing = det == 0
        done = np.all(np.abs(o) < half, axis=1) & ~sing
        reason[active[sing]] = R["singular"]
        off[active[done]] = o[done]
        reason[active[done]] = R["accepted"]
        mv = ~sing & ~done
        big = np.abs(o) >= half
        step_all = np.where(big, np.sign(o), 0)
        over = mv & (moves[active] >= cfg.max_moves)
        reason[active[over]] = R["moves"]
        mv &= ~over
        idx = active[mv]
        step = step_all[mv]
        px[idx] += step[:, 0]
        py[idx] += step[:, 1]
        ps[idx] += step[:, 2]
        moves[idx] += 1
        border = ((px[idx] < b) | (px[idx] > w - 1 - b) | (py[idx] < b) | (py[idx] > h - 1 - b)
                  | (ps[idx] < 1) | (ps[idx] > n_dog - 2))
        reason[idx[border]] = R["border"]
        win = ~border & (np.abs(py[idx] - cy[idx]) > cfg.window_rows)
        reason[idx[win]] = R["window"]
        xy[idx] += np.any(step[:, :2] != 0, axis=1) & ~border & ~win
        active = np.nonzero(reason < 0)[0]

    keep = np.nonzero(reason == R["accepted"])[0]
    c, g, hm = _derivatives(d, ps[keep], py[keep], px[keep])
    contrast = (c << frac) + (np.einsum("ni,ni->n", g, off[keep]) >> 3)
    if cfg.stability:
        low = np.abs(contrast) < cfg.contrast_threshold_fx
        reason[keep[low]] = R["contrast"]
        tr = hm[:, 0, 0] + hm[:, 1, 1]
        det2 = hm[:, 0, 0] * hm[:, 1, 1] - hm[:, 0, 1] ** 2
        r = cfg.edge_r
        edge = ~low & ~((det2 > 0) & (tr * tr * r < (r + 1) ** 2 * det2))
        reason[keep[edge]] = R["edge"]
    ok = reason[keep] == R["accepted"]
    sel = keep[ok]
    feats = np.zeros(len(sel), dtype=FEATURE_DTYPE)
    feats["scale"], feats["y"], feats["x"] = ps[sel], py[sel], px[sel]
    feats["off_x"], feats["off_y"], feats["off_s"] = off[sel, 0], off[sel, 1], off[sel, 2]
    feats["contrast"] = contrast[ok]
    feats["moves"] = moves[sel]
    return (feats, reason, solves, xy) if xy_moves else (feats, reason, solves)


def detect_octave(d: np.ndarray, octave: int, cfg: SiftConfig, words: int | None = None):
    """Features (sorted by y, x, scale) and :class:`KpStats` of one octave.

    ``words``: Kp received only the first ``words`` DoG words of the octave (a frame cut by a camera
    overrun or a FIFO overflow, ``hdl.camera`` / ``hdl.kp.fifo``): Kp processes candidate centre
    ``(x, y)`` when word ``(x, y + kp_lag)`` arrives, so only the candidates whose word came are refined
    (refinement never reads a row later than that word's). The stats then count the whole octave."""
    d = np.asarray(d)
    _, h, w = d.shape
    s, y, x = candidates(d, cfg)
    if words is not None:
        got = (y + cfg.kp_lag) * w + x < words
        s, y, x = s[got], y[got], x[got]
    feats, reason, solves = refine(d, s, y, x, cfg)
    feats["octave"] = octave
    feats = feats[np.lexsort((feats["scale"], feats["x"], feats["y"]))]
    st = KpStats(words=h * w)
    st.border = h * w - int(_interior_mask(h, w, cfg.kp_border).sum())
    st.candidate_words = len(set(zip(y.tolist(), x.tolist())))
    st.quick = int((_interior_mask(h, w, cfg.kp_border) & ~_own_pixel_scale_test(d, cfg).any(axis=0)).sum())
    st.noncandidate = st.words - st.border - st.candidate_words
    for k, r in enumerate(REASONS):
        st.outcomes[r] = int((reason == k).sum())
    st.solves = solves.tolist()
    return feats, st


def detect(dogs, cfg: SiftConfig, words=None):
    """Features of all octaves, sorted by (octave, y, x, scale); and a list of per-octave stats.
    ``words``: per octave, the DoG words Kp received (None: all; see :func:`detect_octave`)."""
    out, stats = [], []
    for o, d in enumerate(dogs):
        f, st = detect_octave(d, o, cfg, None if words is None else words[o])
        out.append(f)
        stats.append(st)
    return np.concatenate(out) if out else np.zeros(0, FEATURE_DTYPE), stats
