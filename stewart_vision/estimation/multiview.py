"""The multiview pose estimate: the plate pose from all cameras' marker corners.

:class:`MultiviewEstimator` (method ``multiview``, the default) takes calibrated pinhole cameras
(intrinsics, plumb_bob distortion, pose T_base_optical) and the platform's rigid marker layout.
Levenberg-Marquardt over the six pose parameters minimises the reprojection error of all visible
marker corners (twelve with three cameras), with an analytic Jacobian through the distortion
model. The rotation is a local perturbation about the fixed base axes, ``R <- exp([w]x) R``,
``t <- t + dt``, which is also the parametrisation of the returned covariance (ROS
PoseWithCovariance: x, y, z, rot_x, rot_y, rot_z about the fixed base axes, m and rad).

Residual conventions: ``rms_residual_px`` is the RMS reprojection distance per corner,
``sqrt(sum |r_i|^2 / N_corners)`` (what OpenCV reports). The covariance is
``sigma^2 (J^T J)^-1`` with ``sigma = max(corner_noise_px, sigma_hat)`` where
``sigma_hat = sqrt(sum |r_i|^2 / (2 N_corners - 6))`` is the per-coordinate residual standard
deviation (degrees-of-freedom corrected), so the covariance is honest for isotropic per-coordinate
corner noise of ``corner_noise_px``.

Nothing here raises on bad measurements: :meth:`PoseEstimator.estimate` returns an invalid
:class:`PoseEstimate` (``pose=None``) with a reason instead.
"""

from __future__ import annotations

from dataclasses import dataclass
import functools
import itertools
import math

import numpy as np

from stewart_vision.camera.model import CameraModel
from stewart_vision.estimation import multiview_kernels as kernels
from stewart_vision.estimation.types import MarkerMeasurement, PoseEstimate, rejected, signed_area
from stewart_vision.geometry.kinematics import inverse_kinematics_arrays
from stewart_vision.geometry.platform import Platform
from stewart_vision.geometry.polygon import SQUARE_CORNER_ORDERINGS, polygon_area_centroid
from stewart_vision.geometry.pose import Pose
from stewart_vision.ranges import check_ranges, ranged

_NO_JAC = np.empty((0, 6))
_AT_REST = np.zeros(0)          # no motion: every corner seen at the reference time
_UNWEIGHTED = np.zeros(0)       # every corner weighs the same


def _unweighted(r: np.ndarray, sw: np.ndarray) -> np.ndarray:
    """The residuals (2N,) of a fit weighted by ``sw`` (N,) per corner, unscaled; 0 for the
    corners of weight 0 (not in the fit)."""
    scale = np.divide(1.0, sw, out=np.zeros_like(sw), where=sw > 0)
    return r * np.repeat(scale, 2)


# The residual scale below which a joint fit counts as exact (px): corners projected from the
# truth leave rounding, not noise, and a test of noise has nothing to measure there.
EXACT_RESIDUAL_PX = 1e-3


def snap_test(r: np.ndarray, j: np.ndarray, dts: np.ndarray, fitted: int) -> float:
    """The F statistic of the constant-snap terms (the fourth power of time, linear and
    angular) that a constant-jerk joint fit leaves out: the fall of the squared residuals
    when they are added (Gauss-Newton about the fit, exact to first order), per term, over
    the residual variance of the larger model (floored at :data:`EXACT_RESIDUAL_PX`).

    ``r`` (2N,) and ``j`` (2N, 24) are the fit's residual and Jacobian (weighted rows as in
    the cost, zero rows for observations of weight 0), ``dts`` (N,) each corner's time (s)
    from the reference, ``fitted`` the residuals that carry weight. Noise gives about 1 (less
    when the corner errors are correlated in time); a motion the cubic does not follow over
    the window leaves a systematic residual of the next order, and much more.
    NaN when the residuals are too few."""
    dof = fitted - 30
    if j.shape[1] != 24 or dof <= 0:
        return float('nan')
    snap = j[:, 18:24] * (np.repeat(np.asarray(dts, dtype=float), 2) / 4)[:, None]
    a = np.hstack([j, snap])
    scale = np.linalg.norm(a, axis=0)
    scale[scale == 0] = 1.0
    # The first 24 columns of Q span the cubic's Jacobian, the last six what the snap adds:
    # the falls of the squared residual at the linearised optima, whether or not the
    # iterations stopped short.
    along = np.linalg.qr(a / scale, mode='reduced')[0].T @ r
    fall = float(along[24:] @ along[24:])
    larger = max(float(r @ r) - float(along @ along), 0.0)
    return (fall / 6) / max(larger / dof, EXACT_RESIDUAL_PX ** 2)


def _writable(a) -> np.ndarray:
    """A writable C-contiguous float64 copy: the one layout the kernels are compiled for. A
    read-only array (Pose.rotation is one) is another numba type, which would compile anew
    inside the first callback (tens of seconds)."""
    return np.array(a, dtype=float, order='C')


_ORDERINGS = np.ascontiguousarray(SQUARE_CORNER_ORDERINGS, dtype=np.int64)


@dataclass
class MultiviewConfig:
    min_markers: int = ranged(
        3, ge=2, le=3, doc='multiview: fewest markers a pose is fitted from',
        hint='one square has a mirror ambiguity near the straight-down view, and the platform '
             'has three')
    max_rms_residual_px: float = ranged(
        0.5, ge=0.0, unit='px', doc='multiview: reject fits whose RMS corner residual is larger')
    corner_noise_px: float = ranged(
        0.03, ge=1e-6, unit='px', doc='multiview: expected corner noise (floor of the '
        'covariance scale)')
    max_iterations: int = ranged(50, ge=1, doc='Levenberg-Marquardt iterations per start')
    check_workspace: bool = True
    cold_start_rms_px: float = ranged(2.0, ge=0.0, unit='px',
                                      doc='try further starts when a fit ends above this')

    def validate(self) -> None:
        """Raise ``ValueError`` (one line, what is allowed) for a field outside its range."""
        check_ranges(self)


@dataclass(frozen=True)
class MotionFit:
    """What :meth:`MultiviewEstimator.fit_motion` found.

    ``estimate``: the pose at the reference time (rejected when the fit failed, did not
    converge, or any observation's RMS corner residual (at its weight) is above
    ``max_rms_residual_px``; its covariance is the pose block with the motion marginalised
    out); ``motion``:
    [v, w(, a, alpha)] about ``centre`` (base axes, m/s, rad/s, m/s^2, rad/s^2)."""

    estimate: PoseEstimate
    motion: np.ndarray
    centre: np.ndarray
    # What :func:`snap_test` takes (residual, Jacobian, times, fitted residuals): None for fewer
    # motion terms or a failed fit.
    snap_inputs: tuple | None = None

    @functools.cached_property
    def lack_of_fit(self) -> float:
        """The constant-jerk fit's lack of fit (:func:`snap_test`, computed when asked: a
        triggered set's twist needs none); NaN for fewer motion terms, a failed fit or too few
        residuals."""
        return float('nan') if self.snap_inputs is None else snap_test(*self.snap_inputs)

    def velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """(linear velocity of the plate origin, angular velocity) at the reference time."""
        v, w = self.motion[:3], self.motion[3:6]
        d = self.estimate.pose.position - self.centre
        return v + np.array([w[1] * d[2] - w[2] * d[1], w[2] * d[0] - w[0] * d[2],
                             w[0] * d[1] - w[1] * d[0]]), w.copy()


class MultiviewEstimator:
    """Least-squares fit of the rigid marker layout to all cameras' corners (see module doc)."""

    def __init__(self, platform: Platform, cameras: dict[str, CameraModel],
                 config: MultiviewConfig | None = None, **overrides):
        self.platform = platform
        self.config = config or MultiviewConfig()
        if overrides:
            unknown = set(overrides) - set(MultiviewConfig.__dataclass_fields__)
            if unknown:
                raise ValueError(f'unknown multiview parameters {sorted(unknown)}; known: '
                                 f'{sorted(MultiviewConfig.__dataclass_fields__)}')
            self.config = MultiviewConfig(**{**self.config.__dict__, **overrides})
        self.config.validate()
        missing = [n for n in platform.cameras.names if n not in cameras]
        if missing:
            raise ValueError(f'multiview needs a camera model for {missing}')
        for n in platform.cameras.names:
            if cameras[n].pose is None:
                raise ValueError(f'camera {n} has no pose (extrinsics) for the multiview method')
        self.cameras = {n: cameras[n] for n in platform.cameras.names}
        self._model = {n: c for n, c in zip(platform.cameras.names,
                                            platform.marker_corners_plate())}
        self._cam_rt = {}
        for n, cam in self.cameras.items():
            inv = cam.pose.inverse()
            self._cam_rt[n] = (inv.rotation, inv.position)
        self._stacks: dict = {}
        self._last: Pose | None = None
        self._last_rt = None        # (rotation, position) of _last, as the fit left them
        kernels.warm_up()

    def reset(self) -> None:
        self._last = self._last_rt = None

    # ---------------------------------------------------------------------------------------------
    def _usable(self, measurements: dict[str, MarkerMeasurement]):
        """({camera: corners (4, 2) px} of the cameras whose corners can be fitted, notes on
        the others). The usual case, every camera with finite corners well away from a
        degenerate quadrilateral, is checked on floats (:meth:`_usable_each` otherwise)."""
        found = {}
        for name in self.platform.cameras.names:
            m = measurements.get(name)
            c = None if m is None else m.corners
            if not (type(c) is np.ndarray and c.shape == (4, 2) and c.dtype == np.float64):
                return self._usable_each(measurements)
            (x0, y0), (x1, y1), (x2, y2), (x3, y3) = c.tolist()
            twice_area = x0 * y1 - x1 * y0 + x1 * y2 - x2 * y1 + x2 * y3 - x3 * y2 + \
                x3 * y0 - x0 * y3
            if not (math.isfinite(x0 + y0 + x1 + y1 + x2 + y2 + x3 + y3)
                    and abs(twice_area) >= 4e-6):      # near the limit: the exact check
                return self._usable_each(measurements)
            found[name] = c
        return found, []

    def _usable_each(self, measurements: dict[str, MarkerMeasurement]):
        used, notes = {}, []
        for name in self.platform.cameras.names:
            m = measurements.get(name)
            if m is None or m.corners is None:
                notes.append(f'{name}: no marker')
                continue
            try:
                c = np.asarray(m.corners, dtype=float).reshape(4, 2)
            except (ValueError, TypeError):
                notes.append(f'{name}: corners are not 4x2')
                continue
            if not np.all(np.isfinite(c)):
                notes.append(f'{name}: non-finite corners')
                continue
            if abs(signed_area(c)) < 1e-6:
                notes.append(f'{name}: degenerate corners')
                continue
            used[name] = c
        return used, notes

    def _stack(self, names: tuple[str, ...]):
        """Per-corner camera parameters of a set of cameras, stacked for one vectorised pass."""
        cached = self._stacks.get(names)
        if cached is None:
            def rep(f):
                return np.concatenate([np.repeat(f(n)[None], 4, axis=0) for n in names])
            cached = dict(
                model=np.concatenate([self._model[n] for n in names]),
                rcb=rep(lambda n: self._cam_rt[n][0]), tcb=rep(lambda n: self._cam_rt[n][1]),
                kk=rep(lambda n: self.cameras[n].k[:2, :2]),
                cc=rep(lambda n: self.cameras[n].k[:2, 2]),
                d=rep(lambda n: np.asarray(self.cameras[n].d, dtype=float).reshape(5)),
                distorted=bool(any(self.cameras[n].has_distortion for n in names)),
                at_rest=np.zeros(4 * len(names)))
            cached = {k: np.ascontiguousarray(v, dtype=float) if isinstance(v, np.ndarray)
                      else v for k, v in cached.items()}
            self._stacks[names] = cached
        return cached

    def _project(self, names, rot: np.ndarray, t: np.ndarray, jac: bool = True):
        """Pixels (4*len(names), 2) of the model corners of ``names`` for plate pose (rot, t),
        and optionally the Jacobian (8*len(names), 6) w.r.t. [dt, w] (base-axis perturbation)."""
        st = self._stack(tuple(names))
        n = len(st['model'])
        px = np.empty((n, 2))
        j = np.empty((2 * n, 6)) if jac else _NO_JAC
        t = _writable(t)
        kernels.project(st['model'], st['rcb'], st['tcb'], st['kk'], st['cc'], st['d'],
                        st['distorted'], st['at_rest'], _writable(rot), t, t, _AT_REST, px, j,
                        jac)
        return px, (j if jac else None)

    def _match(self, observed: dict[str, np.ndarray], rot: np.ndarray,
               t: np.ndarray) -> dict[str, np.ndarray]:
        """Reorder each camera's corners to the model order: the cyclic shift and direction that
        best fit the projection of pose (rot, t) (centroids removed, so translation doesn't
        matter)."""
        names = list(observed)
        pred, _ = self._project(names, rot, t, jac=False)
        obs = np.concatenate([observed[n] for n in names])
        best = kernels.best_orderings(pred, obs, _ORDERINGS)
        return {n: observed[n][_ORDERINGS[k]] for n, k in zip(names, best)}

    def _solve(self, observed: dict[str, np.ndarray], rot: np.ndarray, t: np.ndarray):
        """Levenberg-Marquardt from (rot, t) (multiview_kernels.levenberg_marquardt: the loop
        runs compiled).

        Returns (rot, t, J, residual, iterations, converged); rot is None when not finite.
        """
        names = tuple(observed)
        st = self._stack(names)
        obs = np.concatenate([observed[n] for n in names])
        t0 = _writable(t)
        rot, t, _, r, j, it, converged = kernels.levenberg_marquardt(
            st['model'], st['rcb'], st['tcb'], st['kk'], st['cc'], st['d'], st['distorted'],
            st['at_rest'], obs, _writable(rot), t0, t0, _AT_REST, self.config.max_iterations,
            _UNWEIGHTED)
        u, _, vt = np.linalg.svd(rot)            # re-orthonormalise
        rot = u @ vt
        if not (np.isfinite(rot).all() and np.isfinite(t).all()):
            return None, None, j, r, it, False
        return rot, t, j, r, it, bool(converged)

    def _starts(self, observed: dict[str, np.ndarray]):
        """Start poses, best first, made only when asked for: the warm start (last pose) usually
        converges, and the linear start costs a ray back-projection per marker."""
        if self._last is not None:
            yield self._last
        lin = self._linear_init(observed)
        if lin is not None:
            yield lin
        home = self.platform.home_pose
        yield home
        a = self.platform.envelope.rotation_rad or 0.1
        for sx, sy in itertools.product((-1, 1), repeat=2):
            yield Pose.from_rpy(*home.position, sx * a, sy * a, 0.0)

    def _linear_init(self, observed: dict[str, np.ndarray]) -> Pose | None:
        """Marker centres from back-projected centroids at the depth their apparent size implies,
        then a Kabsch fit of the model marker centres to them (needs >= 3 markers; else None)."""
        if len(observed) < 3:
            return None
        try:
            pts, model = [], []
            side = self.platform.marker_side_m
            centres = {n: c for n, c in zip(self.platform.cameras.names,
                                            self.platform.marker_centres_plate())}
            for n, c in observed.items():
                cam = self.cameras[n]
                area, cen = polygon_area_centroid(c)
                ray = cam.pixels_to_rays(cen[None])[0]
                f = np.sqrt(cam.k[0, 0] * cam.k[1, 1])
                depth = f * side / np.sqrt(area)     # along the optical axis
                p_opt = ray / ray[2] * depth
                pts.append(cam.pose.transform(p_opt))
                model.append(centres[n])
            pts, model = np.array(pts), np.array(model)
            pc, mc = pts.mean(axis=0), model.mean(axis=0)
            h = (model - mc).T @ (pts - pc)
            u, _, vt = np.linalg.svd(h)
            dmat = np.diag([1, 1, np.sign(np.linalg.det(vt.T @ u.T))])
            rot = vt.T @ dmat @ u.T
            pose = Pose.from_matrix(rot, pc - rot @ mc)
            return pose
        except Exception:  # noqa: BLE001 - an initialisation helper must never raise
            return None

    def estimate(self, measurements: dict[str, MarkerMeasurement]) -> PoseEstimate:
        """The plate pose from the measurements (all taken at one instant)."""
        try:
            return self._estimate(measurements)
        except Exception as exc:  # noqa: BLE001 - never raise on bad measurements
            return rejected(f'estimation failed: {exc!r}')

    def matched_corners(self, measurements: dict[str, MarkerMeasurement], rot: np.ndarray,
                        t: np.ndarray) -> dict[str, np.ndarray]:
        """Each usable camera's corners (4, 2) px in the model's order, the order that best
        fits the projection of the plate at (rot, t)."""
        observed, _ = self._usable(measurements or {})
        if not observed:
            return {}
        return self._match(observed, rot, t)

    def fit_motion(self, observations: list[tuple[str, float, np.ndarray]], rot: np.ndarray,
                   t: np.ndarray, start_motion: np.ndarray,
                   weights: np.ndarray | None = None) -> MotionFit:
        """The pose at the reference time and the plate's motion about it, fitted jointly to
        corners seen at other times (multiview_kernels.project with a motion).

        ``observations``: (camera, dt_s, corners (4, 2) px in the model order, as
        :meth:`matched_corners` gives them) with ``dt_s`` the capture time minus the reference
        time, one for the image or one per corner (4,) (a rolling shutter's rows); (rot, t)
        the start pose. ``start_motion``: [v, w] (constant velocity, 6),
        [v, w, a, alpha] (constant acceleration, 12) or [v, w, a, alpha, j, beta] (constant
        jerk, 18) in base axes about the start position,
        which stays the centre of the motion during the fit. ``weights``: one per observation
        (>= 0, the factor of its squared residuals in the cost; None: all 1); the residual
        limit applies to each observation's residual times the square root of its weight, as
        the cost sees it. Never raises: a failed fit's estimate is rejected.
        """
        names, times, corners = zip(*observations)
        st = self._stack(names)
        if all(isinstance(dt, float) for dt in times):        # one instant per image
            dts = np.repeat(np.array(times), 4)
        else:
            dts = np.concatenate([np.broadcast_to(np.asarray(dt, dtype=float), (4,))
                                  for dt in times])
        obs = np.ascontiguousarray(np.concatenate(corners), dtype=float)
        sw = _UNWEIGHTED if weights is None else \
            np.repeat(np.sqrt(np.asarray(weights, dtype=float)), 4)
        centre = _writable(t)
        rot, t, motion, r, j, it, conv = kernels.levenberg_marquardt(
            st['model'], st['rcb'], st['tcb'], st['kk'], st['cc'], st['d'], st['distorted'],
            dts, obs, _writable(rot), centre.copy(), centre, _writable(start_motion),
            self.config.max_iterations, sw)
        u, _, vt = np.linalg.svd(rot)
        rot = u @ vt
        finite = bool(np.isfinite(rot).all() and np.isfinite(t).all()
                      and np.isfinite(motion).all() and np.isfinite(r).all())
        if not finite:
            return MotionFit(rejected('no finite solution', iterations=it), motion, centre)
        raw = r if weights is None else _unweighted(r, sw)
        # The residual limit takes each image's residual at its weight: an image the fit barely
        # uses (an old one, by age) neither moves the pose nor makes the window start over.
        per_obs = np.sqrt(np.add.reduce(r.reshape(-1, 8) ** 2, axis=1) / 8 * 2)   # np.mean's
        worst = float(per_obs.max())
        limit = self.config.max_rms_residual_px
        if not conv:
            estimate = rejected(f'joint fit: no convergence (rms {worst:.3g} px)', worst, it)
        elif worst > limit:
            cam, dt, _ = observations[int(np.argmax(per_obs))]
            estimate = rejected(f'joint fit: rms residual {worst:.3g} px > {limit} px '
                                f'({cam} at {np.mean(dt) * 1e3:+.1f} ms)', worst, it)
        else:
            fitted = len(raw) if weights is None else 8 * int(np.count_nonzero(weights))
            estimate = self._result(rot, t, r, j, float(np.sqrt(raw @ raw * 2 / fitted)), it)
            if estimate.valid and len(motion) == 18:
                return MotionFit(estimate, motion, centre, (r, j, dts, fitted))
        return MotionFit(estimate, motion, centre)

    def _fit(self, observed, start: Pose):
        if start is self._last and self._last_rt is not None:
            rot0, t0 = self._last_rt                  # the warm start: no quaternion round trip
        else:
            rot0, t0 = start.rotation, start.position
        matched = self._match(observed, rot0, t0)
        rot, t, j, r, it, conv = self._solve(matched, rot0, t0)
        if rot is not None:
            rematched = self._match(observed, rot, t)
            if any(not np.array_equal(rematched[n], matched[n]) for n in observed):
                rot2, t2, j2, r2, it2, conv2 = self._solve(rematched, rot, t)
                if rot2 is not None and r2 @ r2 < r @ r:
                    rot, t, j, r, conv = rot2, t2, j2, r2, conv2
                it += it2
        return rot, t, j, r, it, conv

    def _estimate(self, measurements) -> PoseEstimate:
        cfg = self.config
        observed, notes = self._usable(measurements or {})
        if len(observed) < cfg.min_markers:
            return rejected(f'{len(observed)} usable markers, need {cfg.min_markers}'
                            + (f' ({"; ".join(notes)})' if notes else ''))
        n_corners = 4 * len(observed)
        best = None
        total_it = 0
        for start in self._starts(observed):
            rot, t, j, r, it, conv = self._fit(observed, start)
            total_it += it
            if rot is None:
                continue
            rms = float(np.sqrt(r @ r / n_corners))
            if best is None or (conv, -rms) > (best[3], -best[4]):
                best = ((rot, t), j, r, conv, rms)
            if conv and rms <= min(cfg.cold_start_rms_px, cfg.max_rms_residual_px):
                break
        if best is None:
            return rejected('no finite solution', iterations=total_it)
        (rot, t), j, r, conv, rms = best
        if not np.isfinite(rms):
            return rejected('non-finite residual', iterations=total_it)
        if not conv:
            return rejected(f'no convergence (rms {rms:.3g} px)', rms, total_it)
        if rms > cfg.max_rms_residual_px:
            return rejected(f'rms residual {rms:.3g} px > {cfg.max_rms_residual_px} px',
                            rms, total_it)
        result = self._result(rot, t, r, j, rms, total_it)
        if result.valid:
            self._last, self._last_rt = result.pose, (rot, t)
        return result

    def _result(self, rot, t, r, j, rms: float, iterations: int) -> PoseEstimate:
        """The estimate of a converged fit within the residual limit: the workspace check, the
        legs, and the covariance of the pose (the first six columns of ``j``; the others, a
        joint fit's motion, are marginalised out)."""
        cfg = self.config
        pose = Pose.from_matrix(rot, t)
        legs = None
        if cfg.check_workspace:
            legs = ik = inverse_kinematics_arrays(self.platform, t[None], rot[None])
            if not ik.reachable[0]:
                return rejected('pose outside the workspace: leg extensions '
                                f'{np.round(ik.extensions_m[0] * 1e3, 2).tolist()} mm outside '
                                f'stroke {[s * 1e3 for s in self.platform.stroke_m]} mm',
                                rms, iterations)
        dof = max(len(r) - j.shape[1], 1)
        sigma = max(cfg.corner_noise_px, float(np.sqrt(r @ r / dof)))
        try:
            cov = sigma ** 2 * np.linalg.inv(j.T @ j)[:6, :6]
        except np.linalg.LinAlgError:
            return rejected('singular geometry (J^T J not invertible)', rms, iterations)
        if not np.isfinite(cov).all():
            return rejected('non-finite covariance', rms, iterations)
        return PoseEstimate(pose, (cov + cov.T) / 2, True, '', rms, iterations, legs)
