"""numba kernels of the multiview fit: projection with the analytic Jacobian (of a plate at
rest, and of a moving plate seen at other times) and the whole Levenberg-Marquardt loop (the
algorithm of :meth:`MultiviewEstimator._solve`, step for step, without per-call numpy
overhead: ~12 corners and 6 parameters are too small for numpy to pay).

All arrays are C-contiguous float64 (one layout, so numba compiles each kernel once; ``cache``
keeps the compiled code on disk). :func:`warm_up` compiles them.
"""

from __future__ import annotations

import numpy as np

# Before numba: it chooses each kernel's cache directory at the decoration below.
from stewart_vision import kernel_cache
from numba import njit


@njit(cache=True, nogil=True, inline='always')
def _pixel(r, tcb, k, cc, d, distorted, b0, b1, b2, px, i, q, want_grad):
    """Pixel ``px[i]`` of the base-frame point (b0, b1, b2) through one camera (r (3, 3),
    tcb (3,) base->optical, k (2, 2), cc (2,), d (5,) plumb_bob) and, when ``want_grad``,
    ``q`` (2, 3): d px / d point.

    The distortion and its Jacobian are the formula of ``stewart_vision.camera.model.plumb_bob``
    (the reference), written out per point for numba; test/unit/camera/test_camera_model.py
    checks that the two agree to 1e-12. Change both together."""
    p0 = r[0, 0] * b0 + r[0, 1] * b1 + r[0, 2] * b2 + tcb[0]
    p1 = r[1, 0] * b0 + r[1, 1] * b1 + r[1, 2] * b2 + tcb[1]
    p2 = r[2, 0] * b0 + r[2, 1] * b1 + r[2, 2] * b2 + tcb[2]
    x, y = p0 / p2, p1 / p2
    k1 = k2 = q1 = q2 = k3 = r2 = 0.0
    radial = 1.0
    if distorted:
        k1, k2, q1, q2, k3 = d[0], d[1], d[2], d[3], d[4]
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2 * q1 * x * y + q2 * (r2 + 2 * x * x)
        yd = y * radial + q1 * (r2 + 2 * y * y) + 2 * q2 * x * y
    else:
        xd, yd = x, y
    px[i, 0] = k[0, 0] * xd + k[0, 1] * yd + cc[0]
    px[i, 1] = k[1, 0] * xd + k[1, 1] * yd + cc[1]
    if not want_grad:
        return
    if distorted:
        drad = k1 + r2 * (2 * k2 + 3 * k3 * r2)
        j00 = radial + 2 * x * x * drad + 2 * q1 * y + 6 * q2 * x
        j01 = 2 * x * y * drad + 2 * q1 * x + 2 * q2 * y
        j11 = radial + 2 * y * y * drad + 6 * q1 * y + 2 * q2 * x
        e00 = k[0, 0] * j00 + k[0, 1] * j01
        e01 = k[0, 0] * j01 + k[0, 1] * j11
        e10 = k[1, 0] * j00 + k[1, 1] * j01
        e11 = k[1, 0] * j01 + k[1, 1] * j11
    else:
        e00, e01, e10, e11 = k[0, 0], k[0, 1], k[1, 0], k[1, 1]
    iz = 1.0 / p2
    # (2x3) = E @ dn @ r, dn = [[1/z, 0, -x/z], [0, 1/z, -y/z]]
    f00, f01, f02 = e00 * iz, e01 * iz, -(e00 * x + e01 * y) * iz
    f10, f11, f12 = e10 * iz, e11 * iz, -(e10 * x + e11 * y) * iz
    for c in range(3):
        q[0, c] = f00 * r[0, c] + f01 * r[1, c] + f02 * r[2, c]
        q[1, c] = f10 * r[0, c] + f11 * r[1, c] + f12 * r[2, c]


@njit(cache=True, nogil=True)
def project(model, rcb, tcb, kk, cc, d, distorted, dts, rot, t, centre, motion, px, jac,
            want_jac):
    """Pixels ``px`` (N, 2) of the plate-frame corners ``model`` (N, 3) and, when
    ``want_jac``, ``jac`` (2N, 6 + len(motion)): d px / d [dt, w, motion]. Per corner: rcb
    (3, 3), tcb (3,) base->optical, kk (2, 2), cc (2,) intrinsics, d (5,) plumb_bob.

    The plate is at (rot, t) at the reference time; corner ``i`` is seen ``dts[i]`` s after
    it, the plate moved by ``motion`` about the fixed point ``centre``:
    x -> exp([th]x) (x - c) + c + s with th = w dt + alpha dt^2 / 2 + beta dt^3 / 6,
    s = v dt + a dt^2 / 2 + j dt^3 / 6;
    ``motion`` = [] (a plate at rest: every corner at (rot, t)), [v, w] (constant velocity)
    or [v, w, a, alpha] (constant acceleration) or [v, w, a, alpha, j, beta] (constant jerk),
    base axes. The pose perturbation is about
    the base axes, R <- exp([w]x) R, t <- t + dt; the motion's angles are perturbed on the
    left, exp([d th]x) exp([th]x)."""
    q = np.empty((2, 3))
    rd = np.empty((3, 3))
    th = np.empty(3)
    s = np.empty(3)
    moving = motion.shape[0] >= 6
    accel = motion.shape[0] >= 12
    jerk = motion.shape[0] == 18
    last_dt = np.nan
    h = c3 = 0.0
    for i in range(model.shape[0]):
        dt = dts[i]
        if dt != last_dt:            # the corners of one image share their motion
            last_dt = dt
            h = 0.5 * dt * dt if accel else 0.0
            c3 = dt * dt * dt / 6.0 if jerk else 0.0
            for c in range(3):
                th[c] = motion[3 + c] * dt if moving else 0.0
                s[c] = motion[c] * dt if moving else 0.0
                if accel:
                    th[c] += motion[9 + c] * h
                    s[c] += motion[6 + c] * h
                if jerk:
                    th[c] += motion[15 + c] * c3
                    s[c] += motion[12 + c] * c3
            _rodrigues(th, rd)
        m0, m1, m2 = model[i, 0], model[i, 1], model[i, 2]
        a0 = rot[0, 0] * m0 + rot[0, 1] * m1 + rot[0, 2] * m2
        a1 = rot[1, 0] * m0 + rot[1, 1] * m1 + rot[1, 2] * m2
        a2 = rot[2, 0] * m0 + rot[2, 1] * m1 + rot[2, 2] * m2
        x0, x1, x2 = a0 + t[0] - centre[0], a1 + t[1] - centre[1], a2 + t[2] - centre[2]
        y0 = rd[0, 0] * x0 + rd[0, 1] * x1 + rd[0, 2] * x2      # exp([th]x) (x - c)
        y1 = rd[1, 0] * x0 + rd[1, 1] * x1 + rd[1, 2] * x2
        y2 = rd[2, 0] * x0 + rd[2, 1] * x1 + rd[2, 2] * x2
        _pixel(rcb[i], tcb[i], kk[i], cc[i], d[i], distorted, y0 + centre[0] + s[0],
               y1 + centre[1] + s[1], y2 + centre[2] + s[2], px, i, q, want_jac)
        if not want_jac:
            continue
        for row in range(2):
            q0, qa, qb = q[row, 0], q[row, 1], q[row, 2]       # d px / d seen point
            g0 = q0 * rd[0, 0] + qa * rd[1, 0] + qb * rd[2, 0]  # d px / d point at t_ref
            g1 = q0 * rd[0, 1] + qa * rd[1, 1] + qb * rd[2, 1]
            g2 = q0 * rd[0, 2] + qa * rd[1, 2] + qb * rd[2, 2]
            o = 2 * i + row
            jac[o, 0], jac[o, 1], jac[o, 2] = g0, g1, g2
            jac[o, 3] = a1 * g2 - a2 * g1
            jac[o, 4] = a2 * g0 - a0 * g2
            jac[o, 5] = a0 * g1 - a1 * g0
            if not moving:
                continue
            e0 = y1 * qb - y2 * qa                              # d px / d th: y x q
            e1 = y2 * q0 - y0 * qb
            e2 = y0 * qa - y1 * q0
            jac[o, 6], jac[o, 7], jac[o, 8] = q0 * dt, qa * dt, qb * dt
            jac[o, 9], jac[o, 10], jac[o, 11] = e0 * dt, e1 * dt, e2 * dt
            if accel:
                jac[o, 12], jac[o, 13], jac[o, 14] = q0 * h, qa * h, qb * h
                jac[o, 15], jac[o, 16], jac[o, 17] = e0 * h, e1 * h, e2 * h
            if jerk:
                jac[o, 18], jac[o, 19], jac[o, 20] = q0 * c3, qa * c3, qb * c3
                jac[o, 21], jac[o, 22], jac[o, 23] = e0 * c3, e1 * c3, e2 * c3


@njit(cache=True, nogil=True)
def _solve(a, b, out):
    """Solve a x = b (n x n, partial pivoting) into out; False when a is exactly singular
    (what makes np.linalg.solve raise)."""
    m = a.copy()
    v = b.copy()
    n = a.shape[0]
    for c in range(n):
        p = c
        big = abs(m[c, c])
        for r in range(c + 1, n):
            if abs(m[r, c]) > big:
                big, p = abs(m[r, c]), r
        if big == 0.0 or not np.isfinite(big):
            return False
        if p != c:
            for k in range(n):
                m[c, k], m[p, k] = m[p, k], m[c, k]
            v[c], v[p] = v[p], v[c]
        for r in range(c + 1, n):
            f = m[r, c] / m[c, c]
            if f != 0.0:
                for k in range(c, n):
                    m[r, k] -= f * m[c, k]
                v[r] -= f * v[c]
    for c in range(n - 1, -1, -1):
        s = v[c]
        for k in range(c + 1, n):
            s -= m[c, k] * out[k]
        out[c] = s / m[c, c]
    return True


@njit(cache=True, nogil=True)
def _rodrigues(w, out):
    """out = exp([w]x) (the Rodrigues formula), without allocating."""
    angle = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if angle < 1e-12:
        a, b = 1.0, 0.5
    else:
        a, b = np.sin(angle) / angle, (1 - np.cos(angle)) / (angle * angle)
    x, y, z = w[0], w[1], w[2]
    out[0, 0] = 1 - b * (y * y + z * z)
    out[1, 1] = 1 - b * (x * x + z * z)
    out[2, 2] = 1 - b * (x * x + y * y)
    out[0, 1] = -a * z + b * x * y
    out[1, 0] = a * z + b * x * y
    out[0, 2] = a * y + b * x * z
    out[2, 0] = -a * y + b * x * z
    out[1, 2] = -a * x + b * y * z
    out[2, 1] = a * x + b * y * z


@njit(cache=True, nogil=True)
def _rodrigues_times(w, rot, out):
    """out = exp([w]x) @ rot (the Rodrigues formula of geometry.pose)."""
    angle = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    k = np.zeros((3, 3))
    k[0, 1], k[0, 2] = -w[2], w[1]
    k[1, 0], k[1, 2] = w[2], -w[0]
    k[2, 0], k[2, 1] = -w[1], w[0]
    e = np.eye(3)
    if angle < 1e-12:
        e += k
    else:
        k /= angle
        e += np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)
    out[:, :] = e @ rot


@njit(cache=True, nogil=True)
def _residual(px, obs, sw, r, jac, want_jac):
    """r (2N,) = px - obs, and with ``sw`` (N,) each corner's two residuals and (with
    ``want_jac``) its two Jacobian rows scaled by ``sw[i]``."""
    for i in range(px.shape[0]):
        r[2 * i], r[2 * i + 1] = px[i, 0] - obs[i, 0], px[i, 1] - obs[i, 1]
    for i in range(sw.shape[0]):
        r[2 * i] *= sw[i]
        r[2 * i + 1] *= sw[i]
        if want_jac:
            for q in range(jac.shape[1]):
                jac[2 * i, q] *= sw[i]
                jac[2 * i + 1, q] *= sw[i]


@njit(cache=True, nogil=True)
def levenberg_marquardt(model, rcb, tcb, kk, cc, d, distorted, dts, obs, rot0, t0, centre,
                        motion0, max_iterations, sw):
    """Levenberg-Marquardt from (rot0, t0) and ``motion0`` over the corners ``obs`` (N, 2) px
    (:func:`project`; an empty ``motion0`` fits the pose alone), corner i's residual scaled by
    ``sw[i]`` (the square root of its weight; an empty ``sw``: all 1). The cost has a ridge
    ``rho |motion|^2`` with rho 1e-12 of the mean pose curvature (part of the cost, so the
    steps stay consistent with it): a
    window whose stamps cannot tell the motion parameters apart still solves.

    Returns (rot, t, motion, residual (2N,), jacobian (2N, 6 + len(motion)), iterations,
    converged)."""
    n = model.shape[0]
    npar = 6 + motion0.shape[0]
    rot, t, motion = rot0.copy(), t0.copy(), motion0.copy()
    px = np.empty((n, 2))
    jac = np.empty((2 * n, npar))
    jac_n = np.empty((2 * n, npar))
    r = np.empty(2 * n)
    r_n = np.empty(2 * n)
    project(model, rcb, tcb, kk, cc, d, distorted, dts, rot, t, centre, motion, px, jac, True)
    _residual(px, obs, sw, r, jac, True)
    rho = 0.0
    for q in range(6):
        for k in range(2 * n):
            rho += jac[k, q] * jac[k, q]
    rho *= 1e-12 / 6
    cost = r @ r + rho * (motion @ motion)
    lam = 1e-4
    converged = False
    it = 0
    step = np.empty(npar)
    gn = np.empty(npar)
    rot_n = np.empty((3, 3))
    t_n = np.empty(3)
    motion_n = np.empty(motion0.shape[0])
    for it in range(1, max_iterations + 1):
        if not np.isfinite(cost):
            break
        jtj = jac.T @ jac
        g = jac.T @ r
        for q in range(6, npar):
            jtj[q, q] += rho
            g[q] += rho * motion[q - 6]
        predicted = g @ gn if _solve(jtj, g, gn) else np.inf
        if predicted <= 1e-13 * cost + 1e-26:
            converged = True
            break
        accepted = False
        cost_n = np.inf
        for _ in range(14):
            a = jtj.copy()
            for q in range(npar):
                a[q, q] += lam * jtj[q, q]
            if not _solve(a, g, step):
                lam *= 10
                continue
            step *= -1.0
            _rodrigues_times(step[3:6], rot, rot_n)
            t_n[:] = t + step[:3]
            motion_n[:] = motion + step[6:]
            project(model, rcb, tcb, kk, cc, d, distorted, dts, rot_n, t_n, centre, motion_n,
                    px, jac_n, False)
            _residual(px, obs, sw, r_n, jac_n, False)
            cost_n = r_n @ r_n + rho * (motion_n @ motion_n)
            if np.isfinite(cost_n) and cost_n <= cost:
                accepted = True
                break
            lam *= 10
        if not accepted:
            converged = predicted <= 1e-8 * cost + 1e-20
            break
        rot[:, :] = rot_n
        t[:] = t_n
        motion[:] = motion_n
        project(model, rcb, tcb, kk, cc, d, distorted, dts, rot, t, centre, motion, px, jac,
                True)
        _residual(px, obs, sw, r, jac, True)
        cost = r @ r + rho * (motion @ motion)
        lam = max(lam / 10, 1e-9)
        if np.max(np.abs(step)) < 1e-12:
            converged = True
            break
    return rot, t, motion, r, jac, it, converged


@njit(cache=True, nogil=True)
def best_orderings(pred, obs, orderings):
    """Per marker (4 consecutive rows of pred and obs, px), the index into ``orderings``
    (K, 4) of the corner order of obs that best fits pred, centroids removed."""
    m = pred.shape[0] // 4
    out = np.empty(m, dtype=np.int64)
    for i in range(m):
        o = 4 * i
        pcx = (pred[o, 0] + pred[o + 1, 0] + pred[o + 2, 0] + pred[o + 3, 0]) / 4
        pcy = (pred[o, 1] + pred[o + 1, 1] + pred[o + 2, 1] + pred[o + 3, 1]) / 4
        ocx = (obs[o, 0] + obs[o + 1, 0] + obs[o + 2, 0] + obs[o + 3, 0]) / 4
        ocy = (obs[o, 1] + obs[o + 1, 1] + obs[o + 2, 1] + obs[o + 3, 1]) / 4
        best, best_cost = 0, np.inf
        for k in range(orderings.shape[0]):
            cost = 0.0
            for c in range(4):
                q = o + orderings[k, c]
                dx = (obs[q, 0] - ocx) - (pred[o + c, 0] - pcx)
                dy = (obs[q, 1] - ocy) - (pred[o + c, 1] - pcy)
                cost += dx * dx + dy * dy
            if cost < best_cost:
                best, best_cost = k, cost
        out[i] = best
    return out


def warm_up(log=None) -> bool:
    """Compile (or load from the cache) the kernels for the one layout they are called with.
    ``log``: called with one line before compiling when the cache is cold
    (``kernel_cache``). Returns True when it was cold."""
    return kernel_cache.warm_up_group('estimator', _exercise_kernels, log)


def _exercise_kernels() -> None:
    n = 4
    model = np.zeros((n, 3))
    model[:, 0] = [0.0, 0.01, 0.01, 0.0]
    model[:, 1] = [0.0, 0.0, 0.01, 0.01]
    rcb = np.ascontiguousarray(np.repeat(np.eye(3)[None], n, axis=0))
    tcb = np.zeros((n, 3))
    tcb[:, 2] = 1.0
    kk = np.ascontiguousarray(np.repeat((np.eye(2) * 500.0)[None], n, axis=0))
    cc = np.full((n, 2), 100.0)
    d = np.zeros((n, 5))
    obs = np.zeros((n, 2))
    best_orderings(obs, obs, np.zeros((1, 4), dtype=np.int64))
    for distorted in (False, True):
        px, jac = np.empty((n, 2)), np.empty((2 * n, 6))
        project(model, rcb, tcb, kk, cc, d, distorted, np.zeros(n), np.eye(3), np.zeros(3),
                np.zeros(3), np.zeros(0), px, jac, True)       # called from Python (matching)
        for n_motion in (0, 6, 12, 18):
            for sw in (np.zeros(0), np.ones(n)):
                levenberg_marquardt(model, rcb, tcb, kk, cc, d, distorted, np.zeros(n), obs,
                                    np.eye(3), np.zeros(3), np.zeros(3), np.zeros(n_motion), 2,
                                    sw)
