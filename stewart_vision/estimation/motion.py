"""The plate's twist and the time-skew compensation of a frame set (no rclpy).

Each camera of a free-running rig saw the plate at its own stamp ``t_i``. The estimator
publishes the pose at the set's reference time ``t_ref`` (the newest stamp of the set) and
accounts for the motion between the stamps by a joint fit of pose and motion to the corners at
their own times:

* :class:`SkewCompensatedFusion` keeps the matched corners of the last ``window_sets`` frame
  sets (those not older than ``horizon_s``) and fits, in one Levenberg-Marquardt problem
  (:meth:`MultiviewEstimator.fit_motion`), the pose at ``t_ref`` and a constant-jerk motion
  about it: linear and angular velocity, acceleration and jerk in base_link axes, 24 unknowns
  from 8 residuals per camera image (192 with eight sets of three cameras; fewer sets fit
  fewer terms: velocity from two, acceleration from three). A cubic follows the plate over
  the 0.8 s of eight sets at 10 Hz, where a parabola does not (docs/performance.md); each
  image's residuals may be weighted by its age (:func:`age_weights` over ``weight_span_s``;
  by default while the lack of fit of the window's sets shows the cubic's truncation), and
  where that truncation is larger still, the fit takes only the newest
  :data:`SHORT_WINDOW_SETS` sets (``auto`` only). Every fit
  starts from the raw corners, so an error in one set's pose never feeds the next set's
  compensation (a velocity fitted to past estimates does: with a model that follows
  acceleration, that loop oscillates). The twist it publishes is that fit's velocity at
  ``t_ref``.
  A skewed set is published only from a window of at least ``min_sets`` sets (the first sets
  after a start, a gap longer than ``horizon_s`` or a reset are not the pose at any one time:
  they only fill the window, and are returned as rejected). A set whose cameras share one
  stamp (a triggered rig) is the plain fit of its own corners, with no motion model in its
  pose; the window then only gives the twist. A window that the motion model does not fit
  (an observation's residual above ``max_rms_residual_px``: a jolt, a misdetection) is cut
  back to the newest set. A skewed set whose fitted pose the previous full window's motion
  did not predict (``max_prediction_m`` on a leg) is refused, and after a restart so is every
  set until one is predicted: a cubic over the window that does not follow the plate (motion
  faster than the camera rate supports) can still fit the corners within the residual limit
  with a pose a millimetre off. A skewed set whose constant-jerk fit leaves a residual of the
  next order in time (:func:`~stewart_vision.estimation.multiview.snap_test` above
  ``max_lack_of_fit``) is refused too, and so is every set whose window still holds one.
* Estimators without a corner model (the paper method) fuse every set uncompensated, and
  their twist comes from :class:`ConstantVelocityModel`: a least-squares line through the
  positions and rotation vectors of the last ``samples`` estimates.
* :func:`skew_motion` / :func:`predict`: the constant-twist motion of the plate (closed form).

A rolling-shutter camera exposes its rows one after another: :class:`RowTiming` gives each
corner the instant of its own row, and the joint fit takes every corner at that instant. A
set with any such camera goes through the joint fit even when its stamps agree.
"""

from __future__ import annotations

from collections import deque
import copy
import dataclasses
from dataclasses import dataclass

import numpy as np

from stewart_vision.estimation.types import PoseEstimate, rejected
from stewart_vision.ranges import Range, check_ranges, ranged
from stewart_vision.geometry.kinematics import inverse_kinematics_arrays
from stewart_vision.geometry.pose import (Pose, matrix_to_rotation_vector,
                                          rotation_vector_to_matrix)


@dataclass(frozen=True)
class Twist:
    """Plate velocity in base_link axes: linear (m/s) of the plate origin, angular (rad/s)."""

    linear: np.ndarray
    angular: np.ndarray


ZERO_TWIST = Twist(np.zeros(3), np.zeros(3))

# Frame sets in the joint fit: within 1.5x of synchronised cameras at 10, 30 and 60 Hz.
WINDOW_SETS = 8
# A cubic that follows the plate predicts the next set to within this (at the demo speed,
# 0.05 mm of leg median and 0.13 mm at most at 10 Hz, 0.15 mm at 30 Hz; 0.27 mm at 30 Hz on
# the 1 Hz trajectory); one that does not misses it by 1.5 mm median (10 Hz, 0.68 Hz and up:
# docs/performance.md#motion-bandwidth).
MAX_PREDICTION_M = 0.5e-3
# A skewed set whose constant-jerk fit leaves a lack of fit above this (multiview.snap_test, an
# F ratio: about 1 for noise, 5 for 1 in 10^4 sets of white noise) is refused: the cubic does
# not follow the plate over the window. Within the bandwidth of docs/performance.md the most
# seen is 12 (1280x960 at 30 Hz, 47 mm/s), just past it 50 and more at 1280x960 (about 5 at
# 640x480, whose noisier corners hide the cubic's truncation): docs/design/time-and-sync.md.
MAX_LACK_OF_FIT = 20.0
# How the joint fit weighs its images by age (MotionConfig.weighting): auto weighs them while
# the window's sets show the cubic's truncation (the mean lack of fit of its skewed sets above
# AUTO_WEIGHTS_LACK_OF_FIT; noise alone gives about 1), always and never as they say.
WEIGHTINGS = ('auto', 'always', 'never')
# At 10 Hz on the demo trajectory the window's mean is above it for about a third of the sets
# at 1280x960 (where the weights win: 1.52x to 1.45x synchronised) and for none at 640x480 and
# 320x240 (where they lose); white corner noise takes it above now and then (up to 1.6):
# docs/design/time-and-sync.md#the-10-hz-excess-and-the-age-weights.
AUTO_WEIGHTS_LACK_OF_FIT = 1.5
# With auto, while that mean is above SHORT_WINDOW_LACK_OF_FIT the pose comes from the newest
# SHORT_WINDOW_SETS sets only: a shorter cubic truncates less and carries more noise. On the
# bench renders, with and without sensor noise, it wins past the bandwidth (30 Hz on the 1 Hz,
# 50 mm/s trajectory at 640x480: 2.0x to 1.6x synchronised) and leaves the RMS of the cells
# within it as it was; on white corner noise alone it does not win:
# docs/design/time-and-sync.md#the-short-window.
SHORT_WINDOW_SETS = 6
SHORT_WINDOW_LACK_OF_FIT = 2.0
# Which row's exposure instant an image stamp marks, as a fraction of the readout.
STAMP_ROWS = {'first': 0.0, 'middle': 0.5, 'last': 1.0}
# What each entry of readout_s (s) may be; 0 is a global shutter.
READOUT_RANGE = Range(ge=0.0)


@dataclass(frozen=True)
class RowTiming:
    """The rows of a rolling-shutter image: row 0 (top) to row ``height - 1`` exposed
    ``readout_s`` apart, the stamp marking the row at ``stamp_fraction`` of the way (0 the
    first row, 0.5 the middle, 1 the last; :data:`STAMP_ROWS`)."""

    readout_s: float
    height: int
    stamp_fraction: float = 0.0

    @staticmethod
    def per_camera(cameras, readout_s, stamp_row: str, heights: dict) -> dict:
        """{camera: RowTiming} of the cameras with a rolling shutter (readout > 0), from one
        readout per camera in ``cameras`` order; raises ValueError with what is allowed."""
        check_rolling_shutter(cameras, readout_s, stamp_row)
        return {c: RowTiming(float(r), int(heights[c]), STAMP_ROWS[stamp_row])
                for c, r in zip(cameras, readout_s) if r > 0 and c in heights}

    def offsets_s(self, pixels: np.ndarray) -> np.ndarray:
        """Exposure instant minus the stamp (s) of each pixel (N, 2) (x, y), by its row."""
        y = np.asarray(pixels, dtype=float)[:, 1]
        return self.readout_s * (y / max(self.height - 1, 1) - self.stamp_fraction)


class ConstantVelocityModel:
    """A twist fitted to the recent pose estimates (see the module doc)."""

    def __init__(self, samples: int = 5, horizon_s: float = 1.0):
        if samples < 2:
            raise ValueError('the constant-velocity model needs >= 2 samples')
        if not horizon_s > 0:
            raise ValueError('the velocity horizon must be > 0 s')
        self.horizon_ns = int(horizon_s * 1e9)
        self._history: deque = deque(maxlen=int(samples))

    def reset(self) -> None:
        self._history.clear()

    def add(self, stamp_ns: int, pose: Pose) -> None:
        """Add an estimate at ``stamp_ns``."""
        if self._history and stamp_ns <= self._history[-1][0]:
            self.reset()            # time went back: the history says nothing about now
        self._history.append((int(stamp_ns), pose))

    def twist(self, at_ns: int) -> Twist | None:
        """The twist from the estimates within ``horizon_s`` before ``at_ns``; None with fewer
        than two."""
        recent = [e for e in self._history if 0 <= at_ns - e[0] <= self.horizon_ns]
        if len(recent) < 2:
            return None
        t0, ref = recent[-1]
        dt = np.array([(t - t0) * 1e-9 for t, _ in recent])
        pos = np.array([p.position for _, p in recent])
        rot = np.array([matrix_to_rotation_vector(p.rotation @ ref.rotation.T)
                        for _, p in recent])
        a = np.stack([np.ones_like(dt), dt], axis=1)
        (_, v), (_, w) = (np.linalg.lstsq(a, y, rcond=None)[0] for y in (pos, rot))
        return Twist(v, w)


def skew_motion(twist: Twist, centre: np.ndarray, dt_s: float) -> Pose:
    """Base-frame rigid motion of the plate over ``dt_s`` at a constant ``twist``, about the
    plate origin ``centre`` (m, base_link): ``x -> R_d (x - c) + c + v dt``."""
    r = rotation_vector_to_matrix(np.asarray(twist.angular, dtype=float) * dt_s)
    c = np.asarray(centre, dtype=float)
    return Pose.from_matrix(r, c + np.asarray(twist.linear, dtype=float) * dt_s - r @ c)


def predict(pose: Pose, twist: Twist, dt_s: float) -> Pose:
    """``pose`` moved by ``twist`` over ``dt_s``."""
    return skew_motion(twist, pose.position, dt_s).compose(pose)


def age_weights(dts_s, span_s: float) -> np.ndarray | None:
    """The weight of each observation of a joint fit seen ``dts_s`` (s) from the reference
    time: the tricube ``(1 - (|dt| / span_s)^3)^3``, 0 from ``span_s`` on; None (all 1) for
    a span of 0 (no weighting)."""
    if span_s == 0:
        return None
    age = np.minimum(np.abs(np.asarray(dts_s, dtype=float)) / span_s, 1.0)
    return (1.0 - age ** 3) ** 3


def check_rolling_shutter(cameras, readout_s, stamp_row: str) -> None:
    """Raise ValueError unless ``readout_s`` holds one finite readout >= 0 (s) per camera (all
    zeros, a global shutter, may have any length) and ``stamp_row`` is one of
    :data:`STAMP_ROWS`."""
    values = list(readout_s or [])
    if len(values) != len(cameras) and any(values):
        raise ValueError(f'readout_s needs one entry per camera ({len(cameras)}: '
                         f'{list(cameras)}), got {values}')
    if any(READOUT_RANGE.problem(v) for v in values):
        raise ValueError(f'readout_s entries must be finite and {READOUT_RANGE.text()} s (0: a '
                         f'global shutter), got {values}')
    if stamp_row not in STAMP_ROWS:
        raise ValueError(f'stamp_row = {stamp_row!r} is not one of {list(STAMP_ROWS)}')


@dataclass(frozen=True)
class MotionConfig:
    """The motion window of :class:`SkewCompensatedFusion` (its ``window_sets``, ``horizon_s``,
    ``weight_span_s``, ``weighting``)."""
    window_sets: int = ranged(
        WINDOW_SETS, ge=3, le=30, doc='Frame sets in the joint fit of the pose and the plate\'s '
        'motion (it gives the twist; skewed sets publish from three sets on)',
        hint='the constant-acceleration model needs three sets')
    horizon_s: float = ranged(1.0, ge=0.01, le=10.0, unit='s', doc='Sets older than this '
                              'before the newest leave the motion window (a longer gap starts '
                              'it again)')
    weight_span_s: float = ranged(0.9, ge=0.0, le=10.0, unit='s', doc='The span of the age '
                                  'weights (motion_weighting): each image weighs the tricube of '
                                  'its age over it; 0: no age weights (motion_weighting never: '
                                  'every image the same)')
    weighting: str = 'auto'          # one of WEIGHTINGS

    def validate(self) -> None:
        """Raise ``ValueError`` (one line, what is allowed) for a field outside its range."""
        check_ranges(self)
        if self.weighting not in WEIGHTINGS:
            raise ValueError(f'weighting = {self.weighting!r} is not one of {list(WEIGHTINGS)}')


class SkewCompensatedFusion:
    """Fuses frame sets at their reference time and keeps the plate's twist (module doc).

    Args:
        estimator: a pose estimator; with ``fit_motion`` (multiview) the joint fit is used.
        compensate: False fuses every set as if all cameras saw one instant (the baseline).
        window_sets: frame sets in the joint fit (default :data:`WINDOW_SETS`).
        horizon_s: sets older than this before the newest leave the window.
        min_sets: fewest sets a skewed set is published from (the constant-acceleration
            model needs three distinct instants per camera).
        max_prediction_m: a skewed set is refused when the previous full window's motion,
            carried to this set's time, misses its fitted pose by more than this on any leg
            length (m): the model does not follow the motion (faster than the camera rate
            supports), and its pose may be wrong however well it fits the corners.
        weight_span_s: the span (s) of the age weights: the joint fit weighs each image by
            its age (s before the set's reference time) as :func:`age_weights`; 0: no age
            weights (``auto``'s short window still applies; ``never``: every image the
            same).
        weighting: when the age weights apply (:data:`WEIGHTINGS`): ``auto`` while the mean
            lack of fit of the skewed sets in the window is above
            :data:`AUTO_WEIGHTS_LACK_OF_FIT` (the cubic's truncation shows), and then above
            ``short_window_lack_of_fit`` with the newest ``short_window_sets`` sets only;
            ``always`` (the age weights, the whole window), ``never``.
        short_window_sets, short_window_lack_of_fit: (not node parameters) the short
            window of ``auto`` (:data:`SHORT_WINDOW_SETS` sets while the mean lack of fit
            is above :data:`SHORT_WINDOW_LACK_OF_FIT`; 0 sets: never). The lack of fit that
            decides and refuses is always that of the unweighted cubic over the whole window.
        max_lack_of_fit: (not a node parameter: :data:`MAX_LACK_OF_FIT` there) a skewed
            set is refused when its constant-jerk fit's
            :func:`~stewart_vision.estimation.multiview.snap_test` is above this, and so is
            every later set while its window holds that set (the motion is outside the
            window's bandwidth; inf: no test).
    """

    def __init__(self, estimator, compensate: bool = True,
                 window_sets: int = MotionConfig.window_sets,
                 horizon_s: float = MotionConfig.horizon_s, min_sets: int = 3,
                 max_prediction_m: float = MAX_PREDICTION_M,
                 weight_span_s: float = MotionConfig.weight_span_s,
                 max_lack_of_fit: float = MAX_LACK_OF_FIT,
                 weighting: str = MotionConfig.weighting,
                 short_window_sets: int = SHORT_WINDOW_SETS,
                 short_window_lack_of_fit: float = SHORT_WINDOW_LACK_OF_FIT):
        MotionConfig(window_sets=window_sets, horizon_s=horizon_s,
                     weight_span_s=weight_span_s, weighting=weighting).validate()
        if not 1 <= min_sets <= window_sets:
            raise ValueError(f'need 1 <= min_sets ({min_sets}) <= window_sets ({window_sets})')
        if short_window_sets and not min_sets <= short_window_sets:
            raise ValueError(f'need min_sets ({min_sets}) <= short_window_sets '
                             f'({short_window_sets}), or 0 for none')
        self.estimator = estimator
        self.compensate = bool(compensate)
        self.horizon_ns = int(horizon_s * 1e9)
        self.min_sets = int(min_sets)
        self.max_prediction_m = float(max_prediction_m)
        self.max_lack_of_fit = float(max_lack_of_fit)
        self._window: deque = deque(maxlen=int(window_sets))   # (ref_ns, stamps, corners)
        self._state: tuple | None = None   # (ref_ns, rot, t, motion at its origin, full window)
        self._restarted = False            # the model failed since the last checked set
        self._unfollowed_ns: int | None = None   # the last set whose fit showed a lack of fit
        self.weight_span_s = float(weight_span_s)
        self.weighting = weighting
        self._lacks: deque = deque(maxlen=int(window_sets))   # (ref_ns, lack of fit)
        self.short_window_sets = int(short_window_sets)
        self.short_window_lack_of_fit = float(short_window_lack_of_fit)
        self.weighted = False              # the last joint fit weighed its images by age
        self.shortened = False             # the last joint fit took the short window
        self._joint = hasattr(estimator, 'fit_motion')
        self.model = ConstantVelocityModel(samples=5, horizon_s=horizon_s)
        self.compensated = False
        # The last skewed set's lack of fit of the unweighted cubic over its window (NaN: none,
        # no cubic, a triggered set).
        self.lack_of_fit = float('nan')

    def reset(self) -> None:
        self._window.clear()
        self._lacks.clear()
        self._state, self._restarted, self._unfollowed_ns = None, False, None
        self.model.reset()
        reset = getattr(self.estimator, 'reset', None)
        if reset is not None:
            reset()

    def fuse(self, measurements: dict, stamps: dict, ref_ns: int,
             rows: dict | None = None) -> tuple[PoseEstimate, Twist | None]:
        """The pose at ``ref_ns`` (ns) from measurements taken at ``stamps[camera]``, and the
        twist at ``ref_ns`` (None while unknown). ``rows``: the :class:`RowTiming` of the
        rolling-shutter cameras (absent or a zero readout: a global shutter)."""
        self.compensated = self.weighted = self.shortened = False
        self.lack_of_fit = float('nan')
        rows = {c: r for c, r in (rows or {}).items() if r.readout_s > 0}
        skewed = bool(rows) or any(t != ref_ns for t in stamps.values())
        if not self._joint:
            return self._fuse_estimates(measurements, ref_ns)
        if self._window and ref_ns <= self._window[-1][0]:
            self.reset()                      # time went back: the window says nothing now
        while self._window and ref_ns - self._window[0][0] > self.horizon_ns:
            self._window.popleft()
        plain = None
        if not (skewed and self.compensate) or not self._window:
            plain = self.estimator.estimate(measurements)
        start = self._predicted(ref_ns)
        predicted = start if self._state is not None and self._state[4] else None
        if start is None:
            if plain is None or not plain.valid:
                if not skewed or not self.compensate:
                    return plain, None
                plain = self._relaxed_fit(measurements)
                if not plain.valid:
                    return plain, None
            start = (plain.pose.rotation, plain.pose.position, np.zeros(18))
        rot, t, motion = start
        matched = self.estimator.matched_corners(measurements, rot, t)
        if len(matched) < getattr(self.estimator.config, 'min_markers', 1):
            return (plain if plain is not None else
                    rejected(f'{len(matched)} usable markers')), None
        times = {c: self._times(c, (stamps[c] - ref_ns) * 1e-9, corners, rows)
                 for c, corners in matched.items()}
        self._window.append((ref_ns, times, matched))
        fit, restarted = None, ''
        live = len(self._window)          # sets that carry weight in the joint fit
        if len(self._window) >= 2:
            observations = [(c, ts[c] + (t0 - ref_ns) * 1e-9, corners)
                            for t0, ts, m in self._window for c, corners in m.items()]
            weights = self._weights(observations)   # None: every image the same
            if weights is not None:
                ends = np.cumsum([len(m) for _, _, m in self._window])
                live = sum(bool(w.max() > 0) for w in np.split(weights, ends[:-1]))
            # Constant jerk from four weighted sets on (four instants per camera), constant
            # acceleration from three, constant velocity from two.
            fit = self.estimator.fit_motion(
                observations, rot, t, motion[:6 * max(min(live - 1, 3), 0)], weights)
            if not fit.estimate.valid:        # the model does not fit: start over
                restarted, fit = fit.estimate.reason, None
                self._restarted = True
                while len(self._window) > 1:
                    self._window.popleft()
                self._state = None
                live = 1
            elif skewed and self.compensate and len(self._window) >= 4:   # (with the cubic)
                self.lack_of_fit = self._lack_of_fit(fit, weights, observations,
                                                     (rot, t, motion))
                if np.isfinite(self.lack_of_fit):
                    self._lacks.append((ref_ns, self.lack_of_fit))
                if self.lack_of_fit > self.max_lack_of_fit:
                    self._unfollowed_ns = ref_ns     # (whichever check refuses it first)
        full = live >= self.min_sets
        twist = None
        if fit is not None:
            v, w = fit.velocity()
            higher = np.zeros(12)
            higher[:len(fit.motion) - 6] = fit.motion[6:]
            pose = fit.estimate.pose
            self._state = (ref_ns, pose.rotation, pose.position, np.concatenate([v, w, higher]),
                           full)
            twist = Twist(v, w) if full else None
        if skewed and self.compensate:
            if fit is None or not full:
                why = (f'motion window restarted ({restarted})' if restarted else
                       f'motion window filling ({live} of {self.min_sets} sets)')
                return rejected(f'skewed set not published: {why}'), None
            if predicted is None and self._restarted:
                return rejected('skewed set not published: the motion model failed and has '
                                'not predicted a set since'), None
            miss = self._miss(predicted, fit.estimate.pose)
            if miss > self.max_prediction_m:
                return rejected(
                    'skewed set not published: the motion model does not follow the plate '
                    f'(its prediction missed a leg by {miss * 1e3:.2f} mm > '
                    f'{self.max_prediction_m * 1e3:g} mm)'), None
            if self.lack_of_fit > self.max_lack_of_fit:
                return rejected(
                    'skewed set not published: the motion model does not follow the plate '
                    f'over the window (lack of fit {self.lack_of_fit:.3g} > '
                    f'{self.max_lack_of_fit:g})'), None
            if self._unfollowed_ns is not None and self._window[0][0] <= self._unfollowed_ns:
                return rejected(
                    'skewed set not published: the motion model does not follow the plate '
                    f'over the window (its window holds the set of '
                    f'{(ref_ns - self._unfollowed_ns) * 1e-6:.0f} ms ago, whose lack of fit '
                    f'was > {self.max_lack_of_fit:g})'), None
            self._restarted = False
            self.compensated = True
            return fit.estimate, twist
        return plain, twist

    def _lack_of_fit(self, fit, weights, observations, start) -> float:
        """The lack of fit of the unweighted cubic over the window (a weighted fit leans on
        the newest sets and would hide what the older ones show): ``fit``'s own, or, for a
        weighted ``fit``, that of an unweighted one from the same ``start`` (rot, t, motion);
        inf where that fit fails (the cubic does not fit the window's corners)."""
        if weights is None:
            return fit.lack_of_fit
        rot, t, motion = start
        plain = self.estimator.fit_motion(observations, rot, t, motion)
        return plain.lack_of_fit if plain.estimate.valid else float('inf')

    def _weights(self, observations) -> np.ndarray | None:
        """The weight of each of this set's joint fit ``observations`` (in window order),
        or None for every image the same; sets :attr:`weighted` (age weights) and
        :attr:`shortened` (only the newest ``short_window_sets`` sets) as ``weighting`` says:
        for ``auto``, from the mean lack of fit of the earlier skewed sets still in the
        window."""
        if self.weighting == 'never':
            return None
        lack = self._window_lack_of_fit() if self.weighting == 'auto' else 0.0
        self.weighted = bool(self.weight_span_s) and (self.weighting == 'always'
                                                      or lack > AUTO_WEIGHTS_LACK_OF_FIT)
        self.shortened = (self.weighting == 'auto' and lack > self.short_window_lack_of_fit
                          and 0 < self.short_window_sets < len(self._window))
        weights = None
        if self.weighted:
            weights = age_weights([float(np.mean(dt)) for _, dt, _ in observations],
                                  self.weight_span_s)
        if self.shortened:
            sizes = [len(m) for _, _, m in self._window]
            newest = np.arange(len(sizes)) >= len(sizes) - self.short_window_sets
            box = np.repeat(newest.astype(float), sizes)
            weights = box if weights is None else weights * box
        return weights

    def _window_lack_of_fit(self) -> float:
        """The mean lack of fit of the earlier skewed sets still in the window (0: none)."""
        oldest = self._window[0][0]
        lacks = [f for t, f in self._lacks if t >= oldest]
        return sum(lacks) / len(lacks) if lacks else 0.0

    @staticmethod
    def _times(camera: str, dt_s: float, corners: np.ndarray, rows: dict):
        """The instants (s after the set's reference time) its corners were seen at: one for
        a global shutter, one per corner's row for a rolling one."""
        timing = rows.get(camera)
        return dt_s if timing is None else dt_s + timing.offsets_s(corners)

    def _predicted(self, ref_ns: int):
        """(rot, t, motion) of the last fit carried to ``ref_ns`` by its motion; None without
        a recent one."""
        if self._state is None or ref_ns - self._state[0] > self.horizon_ns:
            return None
        t0, rot, pos, motion, _ = self._state
        dt = (ref_ns - t0) * 1e-9
        # Rows (v, w), (a, alpha), (j, beta): the translation and the rotation side by side.
        first, second, third = motion.reshape(3, 2, 3)
        shift, angle = (first + (second / 2 + third * dt / 6) * dt) * dt
        turn = rotation_vector_to_matrix(angle)
        return (turn @ rot, pos + shift,
                np.concatenate([first + (second + third * dt / 2) * dt, second + third * dt,
                                third]).reshape(18))

    def _miss(self, predicted, pose: Pose) -> float:
        """The largest leg-length difference (m) between the predicted (rot, t) and ``pose``;
        0 without a prediction (the first set of a window that fills after a start)."""
        if predicted is None:
            return 0.0
        rot = np.stack([predicted[0], pose.rotation])
        t = np.stack([predicted[1], pose.position])
        legs = inverse_kinematics_arrays(self.estimator.platform, t, rot).extensions_m
        return float(np.abs(legs[0] - legs[1]).max())

    def _relaxed_fit(self, measurements: dict) -> PoseEstimate:
        """The plain fit without the residual limit: a moving plate's skewed set fails the
        limit, yet its fit is a fine start for the joint fit (it is never published)."""
        config = self.estimator.config
        relaxed = copy.copy(self.estimator)
        relaxed.config = dataclasses.replace(config, max_rms_residual_px=float('inf'))
        return relaxed.estimate(measurements)

    def _fuse_estimates(self, measurements: dict, ref_ns: int):
        """Estimators without a corner model: the plain fit, the twist from its estimates."""
        result = self.estimator.estimate(measurements)
        if not result.valid:
            return result, None
        self.model.add(ref_ns, result.pose)
        return result, self.model.twist(ref_ns)
