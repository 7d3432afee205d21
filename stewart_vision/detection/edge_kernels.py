"""Compiled (numba) inner loops of the marker detector (no rclpy).

``marker_detection`` describes the method; these functions are its per-pixel and per-scanline
arithmetic (the outline trace, the edge windows, the line fits), compiled because in numpy the
~150 small array operations per marker cost more than the pixels they read. All are pure:
arrays in, arrays out, no Python objects.

Scanlines: each side of the rough quadrilateral is crossed by image rows (a near-vertical side,
the crossing coordinate u is x) or columns (near-horizontal, u is y); t is the row or column.
A window of 2h+1 pixels across the edge, from outside to inside, gives the local outside and
inside colour-score levels (``nlev`` pixels at each end) and the covered fraction; the
crossing is ``window centre + d (h + 0.5 - coverage)`` (exact for an area-sampled straight
edge while the edge stays clear of the level pixels).

The measuring pass centres its window on the crossing at sub-pixel precision (the pixels at
the two ends count with the fraction of them inside the window). Its half window grows with a
side's edge width (measured in the first pass), so that a defocused or motion-blurred edge
fits between the level pixels, and on such a side the window is re-centred twice on its own
result: a spread that reaches the level pixels then spills into both ends alike, and a
symmetric spread moves the levels but not the crossing.

The compression-aware fit of a JPEG frame (``jpeg_fit``) has two kernels here: the marker's
levels and edge blocks (``jpeg_levels``) and the normal equations of a Gauss-Newton step in the
block-DCT domain (``jpeg_normal_equations``).
"""

from __future__ import annotations

import math

# Before numba: it chooses each kernel's cache directory at the decoration below.
from stewart_vision import kernel_cache  # noqa: F401
import numba
import numpy as np


def kernel_layout(image: np.ndarray) -> np.ndarray:
    """The one array type the compiled kernels see: a read-only C-contiguous (H, W, 3) uint8.
    numba compiles one specialisation per layout and per writable flag, so a BGR view
    (negative stride) or a padded-step image would otherwise stall the first such frame for
    seconds; the copy costs ~1 ms at 1280x960 and is made only for such images. Writable
    images (a message's buffer) get a read-only view (free): in-process frames are read-only,
    and one type instead of two halves the image kernels' compile time. The kernels only
    read the image."""
    if not image.flags.c_contiguous:
        image = np.ascontiguousarray(image)
    if image.flags.writeable:
        image = image.view()
        image.flags.writeable = False
    return image


# Outcomes of edge_points (0: measured)
OK, SIDE_TOO_SHORT, SIDE_AT_BORDER, SIDE_NOT_CLEAN, NOT_FINITE = 0, 1, 2, 3, 4


@numba.njit(cache=True, nogil=True, inline='always')
def _sample(img, isv, t, u, w0, w1, w2, H, W):
    """The weighted sum of the channels at position u of line t (a column if isv, else a
    row), clipped to the image as numpy's take(mode='clip') does: never read outside."""
    if isv:
        y, x = t, u
    else:
        y, x = u, t
    if x < 0:
        x = 0
    elif x >= W:
        x = W - 1
    if y < 0:
        y = 0
    elif y >= H:
        y = H - 1
    return w0 * img[y, x, 0] + w1 * img[y, x, 1] + w2 * img[y, x, 2]


@numba.njit(cache=True, nogil=True)
def _window(img, isv, t, uc, d, h, nlev, w0, w1, w2, H, W):
    """(outside level, contrast, coverage) of the window centred on integer u = uc."""
    n = 2 * h + 1
    s_out = 0.0
    s_in = 0.0
    total = 0.0
    for i in range(n):
        u = uc + d * (i - h)
        s = _sample(img, isv, t, u, w0, w1, w2, H, W)
        total += s
        if i < nlev:
            s_out += s
        elif i >= n - nlev:
            s_in += s
    s_out /= nlev
    contrast = s_in / nlev - s_out
    cov = (total - n * s_out) / max(contrast, 1e-6)
    return s_out, contrast, cov


@numba.njit(cache=True, nogil=True)
def _window_at(img, isv, t, c, d, h, nlev, w0, w1, w2, H, W):
    """(crossing u, contrast, crossing - c) from the window of length 2h+1 centred on the real
    coordinate u = c: pixel p covers [p - 0.5, p + 0.5] and counts with the part of it inside
    the window, in the total and in the level intervals (nlev long at each end)."""
    half = h + 0.5
    lo = c - half
    hi = c + half
    if d > 0:
        o0, o1, i0, i1 = lo, lo + nlev, hi - nlev, hi
    else:
        o0, o1, i0, i1 = hi - nlev, hi, lo, lo + nlev
    s_out = 0.0
    s_in = 0.0
    total = 0.0
    for p in range(int(math.floor(lo + 0.5)), int(math.floor(hi + 0.5)) + 1):
        s = _sample(img, isv, t, p, w0, w1, w2, H, W)
        a = p - 0.5
        b = p + 0.5
        total += s * max(0.0, min(b, hi) - max(a, lo))
        s_out += s * max(0.0, min(b, o1) - max(a, o0))
        s_in += s * max(0.0, min(b, i1) - max(a, i0))
    s_out /= nlev
    contrast = s_in / nlev - s_out
    ev = half - (total - 2.0 * half * s_out) / max(contrast, 1e-6)
    return c + d * ev, contrast, ev


@numba.njit(cache=True, nogil=True)
def _edge_width(img, isv, t, uc, d, h, s_out, contrast, w0, w1, w2, H, W):
    """Pixels of the window (2h+1 long, centred on integer u = uc) between 10 % and 90 % of
    the way from the outside level to the inside one: 1-2 for a sharp edge."""
    n = 0
    for i in range(2 * h + 1):
        u = uc + d * (i - h)
        f = (_sample(img, isv, t, u, w0, w1, w2, H, W) - s_out) / contrast
        if 0.1 < f < 0.9:
            n += 1
    return n


@numba.njit(cache=True, nogil=True)
def _fit(tc, u, w, side, k):
    """Weighted least squares u = a + b tc over the points of side k; (a, b, weight sum)."""
    s0 = s1 = s2 = sy = sty = 0.0
    for i in range(tc.shape[0]):
        if side[i] == k and w[i]:
            s0 += 1.0
            s1 += tc[i]
            s2 += tc[i] * tc[i]
            sy += u[i]
            sty += tc[i] * u[i]
    det = s0 * s2 - s1 * s1
    if det == 0.0:
        return math.nan, math.nan, s0
    return (s2 * sy - s1 * sty) / det, (s0 * sty - s1 * sy) / det, s0


@numba.njit(cache=True, nogil=True)
def edge_points(img, quad, weights, thr, check_bounds, h1, lev1, h2, lev2, step1, min_points):
    """Sub-pixel edge crossings on every scanline of the four sides of ``quad`` (4, 2).

    ``h1``, ``lev1``: half window and level pixels of the re-centring pass (every ``step1``-th
    scanline); ``h2``, ``lev2``: the measuring pass's least half window (a side with wider
    edges gets up to ``h1``) and its level pixels.

    Returns (outcome, side, t, cross, xy, ok, tmid, isv, counts, info): per scanline its side,
    scan coordinate t, crossing coordinate, crossing point xy (x, y) and whether it is clean;
    per side the mid scan coordinate, whether rows cross it, and its scanline count; ``info``
    (3,) = (side, count, of) describing a failed outcome.
    """
    H, W = img.shape[0], img.shape[1]
    w0, w1, w2 = weights[0], weights[1], weights[2]
    cx = 0.25 * (quad[0, 0] + quad[1, 0] + quad[2, 0] + quad[3, 0])
    cy = 0.25 * (quad[0, 1] + quad[1, 1] + quad[2, 1] + quad[3, 1])
    skip = h1 + 5
    slope = np.empty(4)
    off = np.empty(4)
    dirs = np.empty(4, np.int64)
    isv = np.zeros(4, np.bool_)
    tmid = np.empty(4)
    t0s = np.empty(4, np.int64)
    counts = np.zeros(4, np.int64)
    lims = np.empty(4, np.int64)
    info = np.zeros(3, np.int64)
    for k in range(4):
        px, py = quad[k, 0], quad[k, 1]
        qx, qy = quad[(k + 1) % 4, 0], quad[(k + 1) % 4, 1]
        dx, dy = qx - px, qy - py
        if abs(dy) >= abs(dx):
            lo, hi = min(py, qy), max(py, qy)
            slope[k] = dx / dy
            off[k] = px - py * slope[k]
            dirs[k] = 1 if cx > off[k] + cy * slope[k] else -1
            isv[k] = True
            lims[k] = W
        else:
            lo, hi = min(px, qx), max(px, qx)
            slope[k] = dy / dx
            off[k] = py - px * slope[k]
            dirs[k] = 1 if cy > off[k] + cx * slope[k] else -1
            lims[k] = H
        tmid[k] = 0.5 * (lo + hi)
        t0s[k] = math.ceil(lo + skip)
        counts[k] = math.floor(hi - skip) - t0s[k] + 1
        if counts[k] < min_points:
            info[0] = k
            info[1] = int(hi - lo)
            return (SIDE_TOO_SHORT, np.empty(0, np.int64), np.empty(0), np.empty(0),
                    np.empty((0, 2)), np.empty(0, np.bool_), tmid, isv, counts, info)
    total = counts.sum()
    side = np.empty(total, np.int64)
    t = np.empty(total)
    centre = np.empty(total)
    g = 0
    for k in range(4):
        for j in range(counts[k]):
            side[g] = k
            t[g] = t0s[k] + j
            centre[g] = off[k] + t[g] * slope[k]
            g += 1
    min_contrast = 0.5 * thr

    # Pass 1 on every step1-th scanline: only to re-centre pass 2 through a line per side.
    n1 = (total + step1 - 1) // step1
    tc1 = np.empty(n1)
    cr1 = np.empty(n1)
    keep = np.zeros(n1, np.bool_)
    side1 = np.empty(n1, np.int64)
    width1 = np.zeros(n1, np.int64)
    cnt = np.zeros(4, np.int64)
    cnt1 = np.zeros(4, np.int64)
    outb = np.zeros(4, np.int64)
    for i in range(n1):
        gi = i * step1
        k = side[gi]
        side1[i] = k
        cnt1[k] += 1
        uc = int(np.rint(centre[gi]))
        s_out, con, cov = _window(img, isv[k], int(t[gi]), uc, dirs[k], h1, lev1, w0, w1, w2,
                                  H, W)
        cr1[i] = uc + dirs[k] * (h1 + 0.5 - cov)
        tc1[i] = t[gi] - tmid[k]
        good = con > min_contrast and abs(cov - (h1 + 0.5)) < h1 - lev1 - 0.5
        if good:
            width1[i] = _edge_width(img, isv[k], int(t[gi]), uc, dirs[k], h1, s_out, con,
                                    w0, w1, w2, H, W)
        if check_bounds and not (uc >= h1 and uc + h1 < lims[k]):
            good = False
            outb[k] += 1
        keep[i] = good
        if good:
            cnt[k] += 1
    need1 = max(3, min_points // step1)
    kmin = 0
    for k in range(4):
        if cnt[k] < cnt[kmin]:
            kmin = k
    if cnt[kmin] < need1:
        info[0] = kmin
        info[1] = cnt[kmin]
        info[2] = cnt1[kmin]
        outcome = SIDE_AT_BORDER if check_bounds and outb[kmin] * 2 >= cnt1[kmin] \
            else SIDE_NOT_CLEAN
        return (outcome, side, t, np.empty(0), np.empty((0, 2)), np.empty(0, np.bool_), tmid,
                isv, counts, info)
    a1 = np.empty(4)
    b1 = np.empty(4)
    for k in range(4):
        a1[k], b1[k], _ = _fit(tc1, cr1, keep, side1, k)
    # one robust step: refit without crossings more than 1 px off the first line
    cnt[:] = 0
    for i in range(n1):
        k = side1[i]
        if keep[i] and abs(cr1[i] - a1[k] - b1[k] * tc1[i]) >= 1.0:
            keep[i] = False
        if keep[i]:
            cnt[k] += 1
    if cnt.min() >= need1:
        for k in range(4):
            a1[k], b1[k], _ = _fit(tc1, cr1, keep, side1, k)

    # Pass 2 on every scanline, narrow windows on the pass-1 lines: the measurement. Per side
    # the half window holds the median edge width between the level pixels (h2 at least, h1
    # at most); each window is centred on the pass-1 line and, on a side of wide edges (whose
    # spread may reach the level pixels), then twice on its own crossing.
    h2k = np.empty(4, np.int64)
    for k in range(4):
        widths = np.sort(width1[(side1 == k) & keep])
        wk = widths[widths.size // 2] if widths.size else 0
        h2k[k] = min(h1, max(h2, (wk + 2 * lev2 + 1) // 2))
    xy = np.empty((total, 2))
    cross = np.empty(total)
    ok = np.zeros(total, np.bool_)
    for g in range(total):
        k = side[g]
        hk = h2k[k]
        cc = a1[k] + b1[k] * (t[g] - tmid[k])
        if not np.isfinite(cc):
            return (NOT_FINITE, side, t, cross, xy, ok, tmid, isv, counts, info)
        cr, con, ev = cc, 0.0, 0.0
        n_eval = 3 if hk > h2 else 1
        for it in range(n_eval):
            cr, con, ev = _window_at(img, isv[k], int(t[g]), cc, dirs[k], hk, lev2, w0, w1,
                                     w2, H, W)
            if not (con > min_contrast and abs(ev) < hk - lev2):
                break
            if it + 1 < n_eval:
                cc = cr
        cross[g] = cr
        good = con > min_contrast and abs(ev) < hk - lev2
        if check_bounds and not (math.floor(cc - hk) >= 0 and math.floor(cc + hk + 1.0) < lims[k]):
            good = False
        ok[g] = good
        if isv[k]:
            xy[g, 0], xy[g, 1] = cr, t[g]
        else:
            xy[g, 0], xy[g, 1] = t[g], cr
    return (OK, side, t, cross, xy, ok, tmid, isv, counts, info)


@numba.njit(cache=True, nogil=True)
def fit_sides(ft, fu, side, tmid, ok, reject_sigma, reject_floor):
    """Per side the line u = a + b (t - tmid) through the clean points, with one refit
    without points beyond max(reject_sigma * rms, reject_floor); returns (a, b, weight sums,
    rms, ok). ``ok`` is updated in place."""
    n = ft.shape[0]
    tc = np.empty(n)
    for i in range(n):
        tc[i] = ft[i] - tmid[side[i]]
    a = np.empty(4)
    b = np.empty(4)
    s0 = np.empty(4)
    rms = np.empty(4)
    for rnd in range(2):
        for k in range(4):
            a[k], b[k], s0[k] = _fit(tc, fu, ok, side, k)
        ss = np.zeros(4)
        for i in range(n):
            if ok[i]:
                r = fu[i] - a[side[i]] - b[side[i]] * tc[i]
                ss[side[i]] += r * r
        for k in range(4):
            rms[k] = math.sqrt(ss[k] / max(s0[k], 1.0))
        if rnd == 1:
            break
        changed = False
        for i in range(n):
            if ok[i]:
                k = side[i]
                r = fu[i] - a[k] - b[k] * tc[i]
                if abs(r) > max(reject_sigma * rms[k], reject_floor):
                    ok[i] = False
                    changed = True
        if not changed:
            break
    return a, b, s0, rms, ok


@numba.njit(cache=True, nogil=True)
def sampled_mask(img, x0, y0, step, rows, cols, weights, thr):
    """(rows, cols) uint8: 1 where the colour score of pixel (x0 + step j, y0 + step i) is
    above thr. Reads only those pixels (the tracker's search grid)."""
    w0, w1, w2 = float(weights[0]), float(weights[1]), float(weights[2])
    out = np.empty((rows, cols), np.uint8)
    for i in range(rows):
        y = y0 + step * i
        for j in range(cols):
            x = x0 + step * j
            out[i, j] = w0 * img[y, x, 0] + w1 * img[y, x, 1] + w2 * img[y, x, 2] > thr
    return out


@numba.njit(cache=True, nogil=True)
def _first_inside(img, y, a, b, d, w0, w1, w2, thr):
    """First x from a towards b (step d, b included) whose pixel on row y is inside, or
    b + d when there is none."""
    x = a
    while x != b + d:
        if w0 * img[y, x, 0] + w1 * img[y, x, 1] + w2 * img[y, x, 2] > thr:
            return x
        x += d
    return x


@numba.njit(cache=True, nogil=True)
def _row_end(img, y, x, d, lim, w0, w1, w2, thr):
    """From the inside pixel (x, y), the last inside pixel walking in direction d (stops at
    lim, the last column allowed)."""
    while x != lim:
        xn = x + d
        if not (w0 * img[y, xn, 0] + w1 * img[y, xn, 1] + w2 * img[y, xn, 2] > thr):
            break
        x = xn
    return x


@numba.njit(cache=True, nogil=True)
def _next_interval(img, y, pl, pr, x_lo, x_hi, w0, w1, w2, thr):
    """Inside interval of row y connected to the interval [pl, pr] of a neighbouring row:
    (l, r), or (1, 0) when the row has no inside pixel in [pl, pr]."""
    if w0 * img[y, pl, 0] + w1 * img[y, pl, 1] + w2 * img[y, pl, 2] > thr:
        nl = _row_end(img, y, pl, -1, x_lo, w0, w1, w2, thr)
    else:
        nl = _first_inside(img, y, pl + 1, pr, 1, w0, w1, w2, thr)
        if nl > pr:
            return 1, 0
    if w0 * img[y, pr, 0] + w1 * img[y, pr, 1] + w2 * img[y, pr, 2] > thr:
        nr = _row_end(img, y, pr, 1, x_hi - 1, w0, w1, w2, thr)
    else:
        nr = _first_inside(img, y, pr - 1, nl, -1, w0, w1, w2, thr)
    return nl, nr


@numba.njit(cache=True, nogil=True)
def trace_blob(img, sxl, sxr, sy, x_lo, y_lo, x_hi, y_hi, step, weights, thr):
    """Outline of a blob of inside pixels (colour score above thr), traced within columns
    [x_lo, x_hi) and rows [y_lo, y_hi) from the seed row sy, on which the blob lies about
    between columns sxl and sxr (inclusive: e.g. its coarse hits' extent).

    The seed row's interval [l, r] runs from the first to the last inside pixel between sxl
    and sxr, each end walked outwards while inside; then row by row, every ``step``-th row,
    the interval connected to the previous row's is found the same way from that row's ends.
    So only pixels near the outline are read, and a hole inside the blob does not matter as
    long as the seed's columns span it (a row's interval is its outermost extent).  Where a
    row does not continue the blob the rows in between are probed, so the blob's vertical
    extent is exact and a thin slanted part is followed row by row.  Returns (ys, ls, rs,
    touch): the rows top to bottom with their intervals, and bit flags of the bounds the blob
    reached (1 left, 2 top, 4 right, 8 bottom).  No inside pixel between the seed's columns
    gives empty arrays.
    """
    w0, w1, w2 = float(weights[0]), float(weights[1]), float(weights[2])
    n_max = y_hi - y_lo + 4           # at most every row
    ys = np.empty(n_max, np.int64)
    ls = np.empty(n_max, np.int64)
    rs = np.empty(n_max, np.int64)
    touch = 0
    sl, sr = _next_interval(img, sy, sxl, sxr, x_lo, x_hi, w0, w1, w2, thr)
    if sl > sr:
        return ys[:0], ls[:0], rs[:0], touch
    # rows above the seed are stored from the middle of the buffers downwards
    mid = sy - y_lo + 1
    ys[mid], ls[mid], rs[mid] = sy, sl, sr
    first = last = mid
    for d in (-1, 1):
        pl, pr = sl, sr
        y = sy
        g = mid
        while True:
            yn = y + d * step
            if yn < y_lo or yn >= y_hi:
                yn = y_lo if d < 0 else y_hi - 1     # one more row: the bound itself
                if yn == y:
                    touch |= 2 if d < 0 else 8
                    break
            nl, nr = _next_interval(img, yn, pl, pr, x_lo, x_hi, w0, w1, w2, thr)
            if nl > nr:
                # row yn does not continue the blob: probe the rows in between; the blob ends
                # there, or (a thin slanted part) goes on from the last one found
                found = False
                for yi in range(y + d, yn, d):
                    nl, nr = _next_interval(img, yi, pl, pr, x_lo, x_hi, w0, w1, w2, thr)
                    if nl > nr:
                        break
                    g += d
                    ys[g], ls[g], rs[g] = yi, nl, nr
                    pl, pr, y = nl, nr, yi
                    found = True
                if not found:
                    break
                continue
            g += d
            ys[g], ls[g], rs[g] = yn, nl, nr
            pl, pr, y = nl, nr, yn
        if d < 0:
            first = g
        else:
            last = g
    for i in range(first, last + 1):
        if ls[i] == x_lo:
            touch |= 1
        if rs[i] == x_hi - 1:
            touch |= 4
    return ys[first:last + 1], ls[first:last + 1], rs[first:last + 1], touch


# The compression-aware fit (jpeg_fit): the marker's levels, and the normal equations of one
# Gauss-Newton step in the block-DCT domain (the fit's per-pixel model and per-block transforms).

_SQRT2 = math.sqrt(2.0)
_SQRT2PI = math.sqrt(2.0 * math.pi)


@numba.njit(cache=True, nogil=True)
def jpeg_levels(img, x0, y0, x1, y1, corners, band):
    """(luma, inside level, outside level, near) of the patch [y0:y1, x0:x1] of the RGB image
    ``img`` (x1 - x0 and y1 - y0 multiples of 8): its luma (BT.601, JPEG's Y) as float64;
    the medians of that luma well inside (> 3 px) and just outside (3..8 px) the
    quadrilateral ``corners`` (4, 2) (px of the patch) by the signed distance from the
    nearest side line, NaN when a region is empty; ``near`` (H/8, W/8): the patch's 8x8 blocks
    with a pixel centre within ``band`` px of a side line."""
    h, w = y1 - y0, x1 - x0
    luma = np.empty((h, w))
    for y in range(h):
        for x in range(w):
            luma[y, x] = 0.299 * img[y0 + y, x0 + x, 0] + 0.587 * img[y0 + y, x0 + x, 1] \
                + 0.114 * img[y0 + y, x0 + x, 2]
    cx = (corners[0, 0] + corners[1, 0] + corners[2, 0] + corners[3, 0]) / 4.0
    cy = (corners[0, 1] + corners[1, 1] + corners[2, 1] + corners[3, 1]) / 4.0
    nrm = np.empty((4, 2))
    for k in range(4):
        k1 = (k + 1) % 4
        ex = corners[k1, 0] - corners[k, 0]
        ey = corners[k1, 1] - corners[k, 1]
        length = math.hypot(ex, ey)
        nx, ny = -ey / length, ex / length
        if (cx - corners[k, 0]) * nx + (cy - corners[k, 1]) * ny < 0:
            nx, ny = -nx, -ny
        nrm[k, 0], nrm[k, 1] = nx, ny
    core = np.empty(h * w)
    ring = np.empty(h * w)
    nc = nr = 0
    near = np.zeros((h // 8, w // 8), np.bool_)
    for y in range(h):
        for x in range(w):
            inside = np.inf
            for k in range(4):
                v = (x - corners[k, 0]) * nrm[k, 0] + (y - corners[k, 1]) * nrm[k, 1]
                if v < inside:
                    inside = v
            if -8.0 < inside < -3.0:
                ring[nr] = luma[y, x]
                nr += 1
            elif inside > 3.0:
                core[nc] = luma[y, x]
                nc += 1
            if abs(inside) < band:
                near[y // 8, x // 8] = True
    if nc == 0 or nr == 0:
        return luma, np.nan, np.nan, near
    return luma, np.median(core[:nc]), np.median(ring[:nr]), near


# A pixel farther than this many edge widths from a side line takes that side as a step:
# its normal CDF 0 or 1, its density 0 (both within 1e-22 of the exact values).
_FAR_Z = 10.0


@numba.njit(cache=True, nogil=True, fastmath={'reassoc', 'contract', 'nsz', 'arcp'})
def jpeg_normal_equations(p, px, py, centre, obs, wq, dct, dct_xn, dct_yn):
    """(J^T J (18, 18), J^T r (18,)) of jpeg_fit's weighted block-DCT residuals
    ``(obs - DCT(model)) * wq`` over nb blocks, ``J`` their derivatives by the 18 parameters
    ``p`` (the corners' x, y, the four edge widths, the inside and the outside level planes:
    level at ``centre``, slopes per 100 px), the model evaluated at the pixel centres ``px``,
    ``py`` (nb, 8, 8). ``obs`` (nb, 8, 8): the blocks' DCT coefficients; ``wq`` (8, 8): each
    coefficient's weight; ``dct`` (8, 8): the orthonormal DCT-II matrix (a block B's
    coefficients are dct @ B @ dct.T); ``dct_xn``, ``dct_yn`` (nb, 8, 8): the coefficients of
    the blocks' (px - centre) / 100 and (py - centre) / 100.

    The planes enter linearly, so their columns and the model's coefficients are combinations
    of those of the covered fraction (times 1, xn, yn), the constant block and dct_xn, dct_yn:
    each block takes the DCT of those three and of the columns of the corners and widths of the
    sides near it (a side whose normal density is 0 at all 64 pixels has zero columns). Sums
    are reassociated (vectorised): the result differs from numpy's order in the last bits."""
    nb = px.shape[0]
    ata = np.zeros((18, 18))
    atr = np.zeros(18)
    cx = (p[0] + p[2] + p[4] + p[6]) / 4.0
    cy = (p[1] + p[3] + p[5] + p[7]) / 4.0
    # per side k (corner k to corner k + 1): a, e = b - a, 1/|e|, 1/|e|^3, sign, 1/width
    side = np.empty((4, 8))
    for k in range(4):
        k1 = (k + 1) % 4
        ax, ay = p[2 * k], p[2 * k + 1]
        ex, ey = p[2 * k1] - ax, p[2 * k1 + 1] - ay
        n2 = ex * ex + ey * ey
        length = math.sqrt(n2)
        side[k, 0], side[k, 1], side[k, 2], side[k, 3] = ax, ay, ex, ey
        side[k, 4], side[k, 5] = 1.0 / length, 1.0 / (n2 * length)
        side[k, 6] = 1.0 if ((cx - ax) * ey - (cy - ay) * ex) > 0 else -1.0
        side[k, 7] = 1.0 / p[8 + k]
    dct_t = np.ascontiguousarray(dct.T)
    one = np.zeros((8, 8))                    # the constant block's coefficients
    one[0, 0] = dct[0, 0] * dct[0, 0] * 64.0
    # pixel-domain columns: 0..11 corners and widths, 12..14 cov, cov xn, cov yn
    pix = np.empty((15, 8, 8))
    sel = np.empty(15, np.int64)              # the columns a block transforms
    tmp = np.empty((8, 8))
    co = np.empty((15, 8, 8))                 # their DCT coefficients
    arow = np.empty((18, 8, 8))               # the block's weighted nonzero columns
    loc = np.empty(18, np.int64)              # and their parameters
    res = np.empty((8, 8))
    phi = np.empty(4)
    dens = np.empty(4)
    dist = np.empty(4)
    dd = np.empty((4, 4))
    active = np.empty(4, np.bool_)
    for blk in range(nb):
        active[:] = False
        for i in range(8):
            for j in range(8):
                x, y = px[blk, i, j], py[blk, i, j]
                xn, yn = (x - centre[0]) / 100.0, (y - centre[1]) / 100.0
                contrast = (p[12] - p[15]) + (p[13] - p[16]) * xn + (p[14] - p[17]) * yn
                for k in range(4):
                    ax, ay, ex, ey = side[k, 0], side[k, 1], side[k, 2], side[k, 3]
                    il, il3, sign, iw = side[k, 4], side[k, 5], side[k, 6], side[k, 7]
                    ux, uy = x - ax, y - ay
                    cross = ux * ey - uy * ex
                    d = sign * cross * il
                    z = d * iw
                    dist[k] = d
                    if z > _FAR_Z or z < -_FAR_Z:
                        phi[k] = 1.0 if z > 0 else 0.0
                        dens[k] = 0.0
                        continue
                    active[k] = True
                    phi[k] = 0.5 * math.erfc(-z / _SQRT2)
                    dens[k] = math.exp(-0.5 * z * z) * iw / _SQRT2PI
                    bx, by = ax + ex, ay + ey
                    dd[k, 0] = sign * ((y - by) * il + cross * ex * il3)
                    dd[k, 1] = sign * ((bx - x) * il + cross * ey * il3)
                    dd[k, 2] = sign * (-uy * il - cross * ex * il3)
                    dd[k, 3] = sign * (ux * il - cross * ey * il3)
                cov = phi[0] * phi[1] * phi[2] * phi[3]
                for c in range(12):
                    pix[c, i, j] = 0.0
                for k in range(4):
                    if dens[k] == 0.0:
                        continue
                    g = contrast * phi[(k + 1) % 4] * phi[(k + 2) % 4] * phi[(k + 3) % 4] \
                        * dens[k]
                    ia, ib = 2 * k, 2 * ((k + 1) % 4)
                    pix[ia, i, j] += g * dd[k, 0]
                    pix[ia + 1, i, j] += g * dd[k, 1]
                    pix[ib, i, j] += g * dd[k, 2]
                    pix[ib + 1, i, j] += g * dd[k, 3]
                    pix[8 + k, i, j] = -g * dist[k] * side[k, 7]
                pix[12, i, j], pix[13, i, j], pix[14, i, j] = cov, cov * xn, cov * yn
        ns = 0
        for k in range(4):
            if active[k] or active[(k + 3) % 4]:
                sel[ns], sel[ns + 1] = 2 * k, 2 * k + 1
                ns += 2
        for k in range(4):
            if active[k]:
                sel[ns] = 8 + k
                ns += 1
        for c in range(12, 15):
            sel[ns] = c
            ns += 1
        # the selected columns' DCT: dct @ X @ dct.T
        for m in range(ns):
            src = pix[sel[m]]
            for u in range(8):
                for v in range(8):
                    tmp[u, v] = 0.0
                for i in range(8):
                    f = dct[u, i]
                    for v in range(8):
                        tmp[u, v] += f * src[i, v]
            dst = co[m]
            for u in range(8):
                for v in range(8):
                    dst[u, v] = 0.0
                for j in range(8):
                    f = tmp[u, j]
                    for v in range(8):
                        dst[u, v] += f * dct_t[j, v]
        # the block's parameters: its corners and widths, then the six plane levels
        nl = ns - 3
        cc, ccx, ccy = co[nl], co[nl + 1], co[nl + 2]
        cxn, cyn, ob = dct_xn[blk], dct_yn[blk], obs[blk]
        for m in range(nl):
            loc[m] = sel[m]
            for u in range(8):
                for v in range(8):
                    arow[m, u, v] = co[m, u, v] * wq[u, v]
        for m in range(6):
            loc[nl + m] = 12 + m
        for u in range(8):
            for v in range(8):
                wt = wq[u, v]
                model = p[15] * one[u, v] + p[16] * cxn[u, v] + p[17] * cyn[u, v] \
                    + (p[12] - p[15]) * cc[u, v] + (p[13] - p[16]) * ccx[u, v] \
                    + (p[14] - p[17]) * ccy[u, v]
                res[u, v] = (ob[u, v] - model) * wt
                arow[nl, u, v] = cc[u, v] * wt
                arow[nl + 1, u, v] = ccx[u, v] * wt
                arow[nl + 2, u, v] = ccy[u, v] * wt
                arow[nl + 3, u, v] = (one[u, v] - cc[u, v]) * wt
                arow[nl + 4, u, v] = (cxn[u, v] - ccx[u, v]) * wt
                arow[nl + 5, u, v] = (cyn[u, v] - ccy[u, v]) * wt
        na = nl + 6
        a64 = arow.reshape(18, 64)
        r64 = res.reshape(64)
        for m in range(na):
            s = 0.0
            for c in range(64):
                s += a64[m, c] * r64[c]
            atr[loc[m]] += s
            for n in range(m, na):
                s = 0.0
                for c in range(64):
                    s += a64[m, c] * a64[n, c]
                ata[loc[m], loc[n]] += s
    for m in range(18):
        for n in range(m):
            ata[m, n] = ata[n, m]
    return ata, atr
