"""The paper's pose estimate (section 2.3.1): gains, "0" points, the calculation triangle, areas.

What the paper does, step by step, and how each step is read here
------------------------------------------------------------------
1. *px/mm gain and "0" points.* Each camera's marker "middle point" (pixels) minus that camera's
   "0" point (the same point at the home pose), divided by the camera's px/mm gain, is the
   marker's displacement in mm; adding the home coordinates of A, B, C gives X_A, Y_A, ...
   (fig. 4). Readings: (a) the "middle point" is the square's centre, i.e. the intersection of
   the quadrilateral's diagonals when corners are measured (``centre='diagonals'``, default) --
   the image of the square's centre under any perspective; the area centroid of a tilted square's
   image is off by up to ~0.7 px here, which the arccos of step 2 turns into degrees near zero
   tilt (``centre='centroid'`` uses the blob centroid, as a colour-blob detector would).
   (b) The image axes are mapped to the base X/Y axes by the camera's nominal orientation (an
   orthonormal 2x2 ``image_to_base``, measured by the calibration sweep from known X/Y moves; it
   includes the mirror of a camera looking down). (c) The paper's "any displacement in Z only
   changes the squares' size" holds on the optical axis only: off the axis a pinhole's px/mm
   scales with 1/distance. So the gain and the "0" point are tabulated per height by the sweep
   and looked up at the marker's own height (from its area, step 5); with a single height this
   reduces to the paper's constant gain.
2. *Calculation triangle, eqs. 1-5.* In the "triangle frame" (the base frame turned about z so
   that A lies on +y and BC is parallel to x; for the shipped platform A is already on +y and the
   turn is zero): ``Gu = |BC|`` (eq. 1 prints |A'B'| but computes B, C: the formula is used),
   ``hu`` = the height of the triangle from A perpendicular to BC (not the distance to BC's
   midpoint), both of the nominal triangle; the primed values are those of the measured joint XY
   coordinates. ``a_y = arccos(Gu'/Gu)`` (3), ``a_x = arccos(hu'/hu)`` (4),
   ``a_z = atan2(YC' - YB', XC' - XB')`` (5, the slope of B'C', with atan2 for the quadrant).
   With R = Rz(a_z) Ry(a_y) Rx(a_x) (REP 103 roll a_x, pitch a_y, yaw a_z) these are *exact*:
   |B'C'| = Gu cos a_y and the triangle's height is hu cos a_x. The ratios are clipped at 1.
   Near zero tilt arccos is ill-conditioned (a ratio error e gives an angle of sqrt(2 e)): this is
   the method's main weakness against noise and calibration error, and why it is less accurate
   than the multiview fit.
3. *Signs from the areas.* "Higher is larger in area": each marker's height change is read from
   its straightened area (below) with the calibrated rising-gain table, and
   ``a_y > 0`` when B is higher than C (a positive pitch lowers +x, where C is),
   ``a_x > 0`` when A is higher than the mean of B and C (a positive roll raises +y, where A is).
   Comparing calibrated heights rather than raw areas is the same on the nominal rig (all
   cameras equally far from their markers) and stays right when a real rig's cameras differ.
4. *Straightened translation, eqs. 6-7.* After the rotation is known, each joint's rotated
   nominal position is subtracted from its measured one ("rotate the image back"); what is left
   is the translation. Reading: the three joints' residuals are averaged (the triangle's
   centroid is the plate origin), which for exact data equals the paper's use of A alone.
   The marker top is ``marker_height_m`` above its joint along the plate normal; its horizontal
   offset ``h R[:2, 2]`` is removed from the measured marker XY to get the joint XY (the paper
   puts the squares "at the centers of joints"; the correction is a refinement and can be
   switched off with ``correct_marker_height=False``).
5. *dZ from the area, eq. 8.* ``l = sqrt(area)``; ``dZ = (l1 - l0) * gain_rising``, where "the
   rising gain is obtained empirically for different rising values": the sweep records l at
   known heights and the gain is the slope of each segment of that table (piecewise linear in l,
   extrapolated with the end segments), i.e. the table is inverted by interpolation. The area is
   first "straightened": a small square's image area is ``f^2 A cos(theta) / (depth^2
   cos(alpha))`` (theta between its normal and the line of sight, alpha between the line of
   sight and the vertical optical axis), so it is multiplied by ``cos(alpha) / cos(theta)``, with
   the line of sight from the nominal camera position (``cameras.height_above_marker_m`` above the
   marker's home position) and the plate normal of the previous pass. Without the line-of-sight
   term (only cos(tilt)) off-axis markers read heights wrong by ~1 mm, which through the
   height-dependent gain spoils X/Y. Each marker gives its own height change dz_m; the plate's
   ``dZ = mean(dz_m) - h (R[2, 2] - 1)`` (A, B, C are symmetric about the plate origin, so their
   rotation-induced height changes cancel in the mean).
6. *Z of A, B, C, eqs. 9-10* in the triangle frame, with the ± read as the sign of a_x and the
   B/C term of opposite sign for B (at -x) and C (at +x):
   ``Z_A = Lp sin a_x cos a_y + dZ``,
   ``Z_B = +Lp sin60 sin a_y - Lp cos60 sin a_x cos a_y + dZ``,
   ``Z_C = -Lp sin60 sin a_y - Lp cos60 sin a_x cos a_y + dZ``
   (exactly the z of R applied to A, B, C). The pose follows; its inverse kinematics is eqs. 11-22.

Steps 1-6 are iterated three times: the straightening (area factor, marker offset, the height at
which the gain is looked up) needs the rotation and marker positions of the previous pass (the
first pass assumes none).

Calibration
-----------
:class:`PaperCalibration` is what the estimator reads: per camera and sweep height the "0"
point, px/mm gain and sqrt(area); it saves to and loads from YAML. The sweep that measures it
is ``stewart_vision.calibration.paper``: :func:`~stewart_vision.calibration.paper.
calibrate_paper_method` drives a measurement function through a sweep of known heights (at
each height the home XY plus four X/Y moves, no rotation) and fits, per camera and height, the
"0" point, the px/mm gain and sqrt(area); the axes come from the home-height moves. It works
with the simulator, with exact projections (the "sim-free" mode) and on a real platform from
recorded measurements at known poses.

Accuracy
--------
With exact measurements over the motion envelope (±25 mm, ±8°) the remaining error comes from
perspective effects the method does not model (tilted squares' centroids and areas); it is
measured by test/unit/estimation/test_paper_method.py and bench_accuracy.py: with exact
projections about 0.02 mm / 0.03 deg RMS over the envelope (max 0.07 mm, and up to ~0.4 deg
where one tilt is near zero while the others are large: residual perspective errors of
~0.03 mm pass through arccos), 0.03 mm / 0.07 deg RMS with
0.02 px corner noise -- the arccos makes small tilts noise-sensitive -- several times the
multiview fit's error. The returned covariance is a fixed diagonal from ``position_sigma_m`` and
``rotation_sigma_rad`` (defaults 0.1 mm and 2 mrad: about the method's per-axis RMS error over
the envelope with 0.02-0.05 px corner noise at 1280x960), not a per-frame uncertainty;
``rms_residual_px`` is the RMS distance between the measured marker
centroids and the projected marker centres of the estimate when camera models are given (NaN
otherwise) and is informational only (the paper has no residual test).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import yaml

from stewart_vision.camera.model import CameraModel
from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.geometry.platform import Platform
from stewart_vision.geometry.pose import Pose, rpy_to_matrix
from stewart_vision.estimation.types import MarkerMeasurement, PoseEstimate, rejected
from stewart_vision.yaml_files import read_yaml_mapping


# --- calibration data ----------------------------------------------------------------------------
@dataclass
class PaperCalibration:
    """Per camera (A, B, C order) and per sweep height: "0" point, px/mm gain, sqrt(area)."""

    cameras: tuple[str, str, str]
    heights_m: np.ndarray        # (K,) plate height changes of the sweep, increasing, includes 0
    zero_px: np.ndarray          # (3, K, 2) marker centroid at home XY at each height
    gain_px_per_mm: np.ndarray   # (3, K)
    sqrt_area_px: np.ndarray     # (3, K) l = sqrt(area) at home XY at each height
    image_to_base: np.ndarray    # (3, 2, 2) orthonormal: image (u, v) directions in base XY

    def __post_init__(self):
        self.cameras = tuple(self.cameras)
        self.heights_m = np.asarray(self.heights_m, dtype=float).reshape(-1)
        k = len(self.heights_m)
        self.zero_px = np.asarray(self.zero_px, dtype=float).reshape(3, k, 2)
        self.gain_px_per_mm = np.asarray(self.gain_px_per_mm, dtype=float).reshape(3, k)
        self.sqrt_area_px = np.asarray(self.sqrt_area_px, dtype=float).reshape(3, k)
        self.image_to_base = np.asarray(self.image_to_base, dtype=float).reshape(3, 2, 2)
        problems = []
        if len(self.cameras) != 3:
            problems.append('needs three cameras (A, B, C)')
        if k < 1 or np.any(np.diff(self.heights_m) <= 0):
            problems.append('heights_m must be strictly increasing')
        if k > 1 and np.any(np.diff(self.sqrt_area_px, axis=1) <= 0):
            problems.append('sqrt(area) must grow with height (is a camera below its marker, '
                            'or a measurement wrong?)')
        if not np.all(self.gain_px_per_mm > 0):
            problems.append('gains must be > 0')
        arrays = (self.zero_px, self.gain_px_per_mm, self.sqrt_area_px, self.image_to_base)
        if not all(np.all(np.isfinite(a)) for a in arrays):
            problems.append('non-finite values')
        if problems:
            raise ValueError('invalid paper calibration: ' + '; '.join(problems))

    @property
    def home_index(self) -> int:
        return int(np.argmin(np.abs(self.heights_m)))

    def to_dict(self) -> dict:
        return {
            'method': 'paper',
            'heights_m': [float(h) for h in self.heights_m],
            'cameras': {
                name: {
                    'zero_px': self.zero_px[i].tolist(),
                    'gain_px_per_mm': self.gain_px_per_mm[i].tolist(),
                    'sqrt_area_px': self.sqrt_area_px[i].tolist(),
                    'image_to_base': self.image_to_base[i].tolist(),
                } for i, name in enumerate(self.cameras)},
            'camera_order': list(self.cameras),
        }

    @staticmethod
    def from_dict(doc: dict) -> 'PaperCalibration':
        try:
            names = tuple(doc['camera_order'])
            cams = doc['cameras']
            return PaperCalibration(
                names, doc['heights_m'],
                [cams[n]['zero_px'] for n in names],
                [cams[n]['gain_px_per_mm'] for n in names],
                [cams[n]['sqrt_area_px'] for n in names],
                [cams[n]['image_to_base'] for n in names])
        except (KeyError, TypeError) as exc:
            raise ValueError(f'not a paper-method calibration: missing {exc}') from exc

    def save(self, path: str) -> None:
        with open(path, 'w', encoding='utf-8') as f:
            f.write('# stewart_vision paper-method calibration (section 2.3.1): per camera and\n'
                    '# sweep height the "0" point, px/mm gain and sqrt(area) of its marker.\n')
            yaml.safe_dump(self.to_dict(), f, sort_keys=False)

    @staticmethod
    def load(path: str) -> 'PaperCalibration':
        return PaperCalibration.from_dict(read_yaml_mapping(path, 'paper calibration'))


# --- the estimator -------------------------------------------------------------------------------
def _interp(x: float, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Piecewise-linear interpolation of ys (K, ...) at x, extrapolated with the end segments."""
    if len(xs) == 1:
        return ys[0]
    j = int(np.clip(np.searchsorted(xs, x) - 1, 0, len(xs) - 2))
    w = (x - xs[j]) / (xs[j + 1] - xs[j])
    return ys[j] * (1 - w) + ys[j + 1] * w


def diagonal_centre(corners: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Intersection of the quadrilateral's diagonals: the image of the square's centre under any
    perspective (the area centroid of a tilted square's image is not); ``fallback`` when the
    diagonals are degenerate or the corners not finite."""
    q = np.asarray(corners, dtype=float).reshape(4, 2)
    d1, d2 = q[2] - q[0], q[3] - q[1]
    den = d1[0] * d2[1] - d1[1] * d2[0]
    if not np.all(np.isfinite(q)) or abs(den) < 1e-9 * (d1 @ d1 + d2 @ d2):
        return fallback
    s = ((q[1] - q[0])[0] * d2[1] - (q[1] - q[0])[1] * d2[0]) / den
    return q[0] + s * d1


def _ratio(r: float) -> float:
    """Clip a length ratio to [0, 1]; within rounding of 1 it is 1 (so home gives exact zeros)."""
    return 1.0 if r >= 1.0 - 1e-12 else max(r, 0.0)


def _rz2(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


class PaperMethodEstimator:
    """Section 2.3.1 of the paper (see the module docstring for the readings)."""

    def __init__(self, platform: Platform, calibration: PaperCalibration | None = None,
                 cameras: dict[str, CameraModel] | None = None,
                 paper_calibration_file: str | None = None, passes: int = 3,
                 correct_marker_height: bool = True, check_workspace: bool = True,
                 position_sigma_m: float = 1e-4, rotation_sigma_rad: float = 2e-3,
                 centre: str = 'diagonals', **unknown):
        if unknown:
            raise ValueError(f'unknown paper-method parameters {sorted(unknown)}')
        if calibration is None and paper_calibration_file:
            calibration = PaperCalibration.load(paper_calibration_file)
        if calibration is None:
            raise ValueError('the paper method needs a calibration (PaperCalibration or '
                             'paper_calibration_file; stewart_vision.calibration.paper.'
                             'nominal_paper_calibration derives one from camera models)')
        if tuple(calibration.cameras) != tuple(platform.cameras.names):
            raise ValueError(f'calibration is for cameras {calibration.cameras}, the platform '
                             f'has {platform.cameras.names}')
        if centre not in ('diagonals', 'centroid'):
            raise ValueError("paper-method centre must be 'diagonals' or 'centroid', "
                             f'got {centre!r}')
        self.centre = centre
        self.platform, self.calibration, self.cameras = platform, calibration, cameras
        self.passes = max(1, int(passes))
        self.correct_marker_height = bool(correct_marker_height)
        self.check_workspace = bool(check_workspace)
        self.covariance = np.diag([position_sigma_m ** 2] * 3 + [rotation_sigma_rad ** 2] * 3)
        joints = platform.upper_joints_plate
        # Triangle frame: base turned about z by psi so that A lies on +y.
        self.psi = float(np.arctan2(joints[0, 1], joints[0, 0]) - np.pi / 2)
        self.q2 = _rz2(self.psi)
        self.lp = float(np.mean(np.linalg.norm(joints[:, :2], axis=1)))
        tri = joints[:, :2] @ self.q2            # row-vector form of q2.T @ p
        self.gu = float(np.linalg.norm(tri[2] - tri[1]))
        self.hu = float(abs(tri[0, 1] - (tri[1, 1] + tri[2, 1]) / 2))
        home = platform.home_pose
        self.home_markers = home.transform(platform.marker_centres_plate())
        self.h = platform.marker_height_m
        self.camera_height = platform.cameras.height_above_marker_m
        self.last_triangle: dict = {}

    def reset(self) -> None:
        self.last_triangle = {}

    def estimate(self, measurements: dict[str, MarkerMeasurement]) -> PoseEstimate:
        try:
            return self._estimate(measurements or {})
        except Exception as exc:  # noqa: BLE001 - never raise on bad measurements
            return rejected(f'paper method failed: {exc!r}')

    def _estimate(self, measurements) -> PoseEstimate:
        cal = self.calibration
        cents, ls = [], []
        for name in cal.cameras:
            m = measurements.get(name)
            if m is None or m.centroid is None:
                return rejected(f'the paper method needs all three markers ({name}: none)')
            c = np.asarray(m.centroid, dtype=float).reshape(2)
            if self.centre == 'diagonals' and m.corners is not None:
                c = diagonal_centre(m.corners, c)
            area = float(m.area)
            if not (np.all(np.isfinite(c)) and np.isfinite(area) and area > 0):
                return rejected(f'{name}: non-finite centroid or area')
            cents.append(c)
            ls.append(np.sqrt(area))
        rot, offsets, dz = np.eye(3), np.zeros((3, 2)), np.zeros(3)
        for _ in range(self.passes):
            rot, position, info = self._pass(np.array(cents), np.array(ls), rot, offsets, dz)
            offsets, dz = info['marker_offset_xy'], info['marker_dz']
        if not (np.all(np.isfinite(rot)) and np.all(np.isfinite(position))):
            return rejected('non-finite result')
        pose = Pose.from_matrix(rot, position)
        self.last_triangle = info
        rms = self._centroid_rms(pose, cents)
        legs = None
        if self.check_workspace:
            legs = ik = inverse_kinematics(self.platform, pose)
            if not ik.reachable[0]:
                return rejected('pose outside the workspace: leg extensions '
                                f'{np.round(ik.extensions_m[0] * 1e3, 2).tolist()} mm', rms, 1)
        return PoseEstimate(pose, self.covariance.copy(), True, '', rms, self.passes, legs)

    def _pass(self, cents: np.ndarray, ls: np.ndarray, rot: np.ndarray, offsets: np.ndarray,
              dz_prev: np.ndarray):
        cal = self.calibration
        dz = np.zeros(3)
        joints_xy = np.zeros((3, 2))
        marker_offsets = np.zeros((3, 2))
        for i in range(3):
            # "Straightened" area: a small square's image area is f^2 A cos(theta) / (depth^2
            # cos(alpha)), theta between its normal and the line of sight, alpha between the line
            # of sight and the (vertical) optical axis; straightened, cos(theta) = cos(alpha) = 1.
            depth = self.camera_height - dz_prev[i]
            sight = np.array([-offsets[i, 0], -offsets[i, 1], depth])
            sight /= np.linalg.norm(sight)
            cos_theta = float(np.clip(abs(rot[:, 2] @ sight), 0.1, 1.0))
            cos_alpha = float(sight[2])
            l_straight = ls[i] * np.sqrt(cos_alpha / cos_theta)
            dz[i] = float(_interp(l_straight, cal.sqrt_area_px[i], cal.heights_m))   # eq. 8
            zero = _interp(dz[i], cal.heights_m, cal.zero_px[i])
            gain = float(_interp(dz[i], cal.heights_m, cal.gain_px_per_mm[i]))
            d_mm = cal.image_to_base[i] @ (cents[i] - zero) / gain
            marker_xy = self.home_markers[i, :2] + d_mm * 1e-3
            marker_offsets[i] = d_mm * 1e-3
            if self.correct_marker_height:
                marker_xy = marker_xy - self.h * rot[:2, 2]
            joints_xy[i] = marker_xy
        # Calculation triangle in the triangle frame (A on +y, BC along x).
        a, b, c = joints_xy @ self.q2                                  # q2.T @ p per row
        bc = c - b
        gu_m = float(np.linalg.norm(bc))                               # eq. 1
        hu_m = float(abs(bc[0] * (a - b)[1] - bc[1] * (a - b)[0]) / gu_m)   # eq. 2
        ay = float(np.arccos(_ratio(gu_m / self.gu)))                 # eq. 3
        ax = float(np.arccos(_ratio(hu_m / self.hu)))                 # eq. 4
        az = float(np.arctan2(bc[1], bc[0]))                           # eq. 5
        # Signs: higher is larger in area.
        if dz[2] > dz[1]:
            ay = -ay
        if dz[0] < (dz[1] + dz[2]) / 2:
            ax = -ax
        r_tri = rpy_to_matrix(ax, ay, az)
        q3 = np.eye(3)
        q3[:2, :2] = self.q2
        rot = q3 @ r_tri @ q3.T
        d_z = float(np.mean(dz) - self.h * (rot[2, 2] - 1.0))
        # Eqs. 9-10 (triangle frame) and the straightened translation (eqs. 6-7).
        s60, c60 = np.sin(np.pi / 3), np.cos(np.pi / 3)
        z_a = self.lp * np.sin(ax) * np.cos(ay) + d_z
        z_b = self.lp * s60 * np.sin(ay) - self.lp * c60 * np.sin(ax) * np.cos(ay) + d_z
        z_c = -self.lp * s60 * np.sin(ay) - self.lp * c60 * np.sin(ax) * np.cos(ay) + d_z
        rotated = self.platform.upper_joints_plate @ rot.T
        shift = np.mean(joints_xy - rotated[:, :2], axis=0)
        home = self.platform.home_pose.position
        position = np.array([home[0] + shift[0], home[1] + shift[1], home[2] + d_z])
        info = {'Gu': self.gu, 'hu': self.hu, "Gu'": gu_m, "hu'": hu_m,
                'a_x': ax, 'a_y': ay, 'a_z': az, 'dZ': d_z, 'marker_dz': dz.copy(),
                'marker_offset_xy': marker_offsets,
                'joints_base': np.column_stack([joints_xy, home[2] + np.array([z_a, z_b, z_c])])}
        return rot, position, info

    def _centroid_rms(self, pose: Pose, cents) -> float:
        if not self.cameras:
            return float('nan')
        try:
            centres = pose.transform(self.platform.marker_centres_plate())
            err = [self.cameras[n].project(centres[i][None])[0] - cents[i]
                   for i, n in enumerate(self.calibration.cameras)]
            return float(np.sqrt(np.mean(np.sum(np.square(err), axis=1))))
        except Exception:  # noqa: BLE001 - informational only
            return float('nan')
