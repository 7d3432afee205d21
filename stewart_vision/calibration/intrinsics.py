"""Camera intrinsics (K and plumb_bob distortion) from images of a chessboard or ChArUco board.

Pipeline: detect the board's corners in every image (sub-pixel), keep the views that add
something (near-duplicates of an already kept view are skipped: a board waved slowly gives
hundreds of nearly identical frames), check that the kept corners cover the image (distortion
is only observable where there are corners), run ``cv2.calibrateCamera``, drop views whose
reprojection error is far above the others (a misdetection, motion blur) and calibrate again.

Units: pixels for image points and errors, metres for board geometry. The result is written
as a camera_calibration_parsers YAML (``camera_model.save_camera_info``), the file a ROS
``camera_info`` publisher and the pose estimator load.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from stewart_vision.calibration import CalibrationError, to_gray
from stewart_vision.calibration.board_scene import ChessboardSpec
from stewart_vision.camera.model import CameraModel


@dataclass(frozen=True)
class CharucoSpec:
    """A ChArUco board: ``squares_x`` x ``squares_y`` squares of ``square_m`` with ArUco
    markers of ``marker_m`` from ``dictionary`` (an ``cv2.aruco.DICT_*`` name)."""

    squares_x: int = 7
    squares_y: int = 5
    square_m: float = 0.03
    marker_m: float = 0.022
    dictionary: str = 'DICT_4X4_50'

    def board(self):
        if not 0 < self.marker_m < self.square_m:
            raise CalibrationError(f'ChArUco markers ({self.marker_m * 1e3:g} mm) must be '
                                   f'smaller than its squares ({self.square_m * 1e3:g} mm)')
        try:
            dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        except AttributeError as exc:
            raise CalibrationError(f'unknown ArUco dictionary {self.dictionary!r}') from exc
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_m,
                                      self.marker_m, dictionary)


@dataclass
class BoardView:
    """The board's corners found in one image: image points (N, 2) px, object points (N, 3) m
    in the board frame."""

    name: str
    image_points: np.ndarray
    object_points: np.ndarray


def find_chessboard(image: np.ndarray, board: ChessboardSpec) -> np.ndarray | None:
    """(cols * rows, 2) sub-pixel inner corners (px) in OpenCV order, or None if not found.

    Finds the board with findChessboardCornersSB (robust to blur; falls back to
    findChessboardCorners), then refines every corner with cornerSubPix. The refinement
    matters: on rendered boards SB's own corners (0.1 px RMS) left a +0.2 % focal-length bias
    that the extrinsics then absorbed; refined, fx comes out within 0.05 %.
    """
    gray = to_gray(image)
    flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_NORMALIZE_IMAGE
    ok, corners = cv2.findChessboardCornersSB(gray, board.pattern_size, flags=flags)
    if not ok:
        ok, corners = cv2.findChessboardCorners(
            gray, board.pattern_size,
            cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not ok:
            return None
    corners = cv2.cornerSubPix(
        gray, np.ascontiguousarray(corners, dtype=np.float32).reshape(-1, 1, 2), (5, 5),
        (-1, -1), (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4))
    return corners.reshape(-1, 2).astype(np.float64)


def detect_board(image: np.ndarray, board, name: str = '') -> BoardView | None:
    """Board corners of one image for a ChessboardSpec or CharucoSpec; None if not found."""
    if isinstance(board, ChessboardSpec):
        corners = find_chessboard(image, board)
        if corners is None:
            return None
        return BoardView(name, corners, board.object_points())
    if isinstance(board, CharucoSpec):
        charuco = board.board()
        detector = cv2.aruco.CharucoDetector(charuco)
        corners, ids, _, _ = detector.detectBoard(to_gray(image))
        if ids is None or len(ids) < 6:
            return None
        obj = charuco.getChessboardCorners()[ids.ravel()]
        return BoardView(name, corners.reshape(-1, 2).astype(np.float64),
                         np.asarray(obj, dtype=np.float64).reshape(-1, 3))
    raise TypeError(f'unsupported board {board!r}')


def coverage(views: list[BoardView], width: int, height: int, cells: tuple[int, int] = (8, 6)
             ) -> float:
    """Fraction of a cells[0] x cells[1] grid over the image that holds at least one corner."""
    hit = np.zeros(cells[::-1], dtype=bool)
    for v in views:
        i = np.clip((v.image_points[:, 0] / width * cells[0]).astype(int), 0, cells[0] - 1)
        j = np.clip((v.image_points[:, 1] / height * cells[1]).astype(int), 0, cells[1] - 1)
        hit[j, i] = True
    return float(hit.mean())


def _view_distance(a: BoardView, b: BoardView) -> float:
    """Mean corner displacement (px) between two views of the same corners; inf if they differ."""
    if a.image_points.shape != b.image_points.shape or not np.array_equal(a.object_points,
                                                                          b.object_points):
        return float('inf')
    d = np.linalg.norm(a.image_points - b.image_points, axis=1).mean()
    # The same board seen turned half round lists its corners backwards.
    d_rev = np.linalg.norm(a.image_points - b.image_points[::-1], axis=1).mean()
    return float(min(d, d_rev))


def select_views(views: list[BoardView], width: int, height: int,
                 min_move_px: float | None = None, max_views: int = 40
                 ) -> tuple[list[BoardView], list[tuple[str, str]]]:
    """Keep views whose corners moved at least min_move_px (mean, default 2 % of the image
    diagonal) from every kept view; at most max_views, spread evenly over the sequence.

    Returns (kept, skipped) with skipped a list of (name, reason).
    """
    if min_move_px is None:
        min_move_px = 0.02 * float(np.hypot(width, height))
    kept, skipped = [], []
    for v in views:
        nearest = min((_view_distance(v, k) for k in kept), default=float('inf'))
        if nearest < min_move_px:
            skipped.append((v.name, f'near-duplicate (corners moved {nearest:.1f} px)'))
        else:
            kept.append(v)
    if len(kept) > max_views:
        keep = set(np.linspace(0, len(kept) - 1, max_views).round().astype(int))
        skipped += [(v.name, 'more views than max_views') for i, v in enumerate(kept)
                    if i not in keep]
        kept = [v for i, v in enumerate(kept) if i in keep]
    return kept, skipped


@dataclass
class IntrinsicsResult:
    """A calibration: the camera, its RMS reprojection error and what went into it."""

    camera: CameraModel
    rms_px: float                              # over all corners of the used views
    per_view_rms_px: dict[str, float]          # by view name
    used: list[str]
    skipped: list[tuple[str, str]] = field(default_factory=list)   # (name, reason)
    coverage: float = 0.0                      # fraction of image cells with corners
    board_poses: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    std_k: np.ndarray | None = None            # 1-sigma of fx, fy, cx, cy (px)

    def summary(self) -> str:
        k, d = self.camera.k, self.camera.d
        worst = max(self.per_view_rms_px.items(), key=lambda kv: kv[1])
        lines = [
            f'camera {self.camera.name}: {self.camera.width} x {self.camera.height} px, '
            f'{len(self.used)} views used, {len(self.skipped)} skipped, '
            f'coverage {100 * self.coverage:.0f} % of the image',
            f'  fx {k[0, 0]:.2f} fy {k[1, 1]:.2f} cx {k[0, 2]:.2f} cy {k[1, 2]:.2f} px'
            + (f' (1-sigma {", ".join(f"{s:.2f}" for s in self.std_k)})'
               if self.std_k is not None else ''),
            f'  d (k1 k2 p1 p2 k3) {" ".join(f"{v:.5f}" for v in d)}',
            f'  RMS reprojection error {self.rms_px:.3f} px; worst view {worst[0]} '
            f'{worst[1]:.3f} px',
        ]
        return '\n'.join(lines)


def calibrate_views(views: list[BoardView], width: int, height: int, name: str = 'camera',
                    fix_k3: bool = True, fix_tangential: bool = False,
                    min_views: int = 8, min_coverage: float = 0.5,
                    outlier_factor: float = 3.0) -> IntrinsicsResult:
    """cv2.calibrateCamera over board views (already selected), with one outlier pass.

    Args:
        fix_k3: keep k3 = 0 (recommended for ordinary webcams: k3 overfits the image corners).
        fix_tangential: keep p1 = p2 = 0.
        min_views, min_coverage: below these the calibration is refused (CalibrationError).
        outlier_factor: views with an RMS error above this times the median are dropped.
    """
    if len(views) < min_views:
        raise CalibrationError(
            f'only {len(views)} usable board views (need {min_views}): show the board at more '
            'positions and angles')
    cover = coverage(views, width, height)
    if cover < min_coverage:
        raise CalibrationError(
            f'board corners cover only {100 * cover:.0f} % of the image (need '
            f'{100 * min_coverage:.0f} %): move the board into the image corners and edges')
    flags = 0
    if fix_k3:
        flags |= cv2.CALIB_FIX_K3
    if fix_tangential:
        flags |= cv2.CALIB_ZERO_TANGENT_DIST
    skipped = []
    for attempt in range(2):
        obj = [v.object_points.astype(np.float32) for v in views]
        img = [v.image_points.astype(np.float32).reshape(-1, 1, 2) for v in views]
        rms, k, d, rvecs, tvecs, std_in, _, per_view = cv2.calibrateCameraExtended(
            obj, img, (width, height), None, None, flags=flags,
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12))
        per_view = np.asarray(per_view).ravel()
        limit = outlier_factor * max(float(np.median(per_view)), 0.05)
        bad = per_view > limit
        if attempt == 1 or not np.any(bad) or len(views) - int(bad.sum()) < min_views:
            break
        skipped += [(v.name, f'reprojection error {e:.2f} px > {limit:.2f} px')
                    for v, e, b in zip(views, per_view, bad) if b]
        views = [v for v, b in zip(views, bad) if not b]
    camera = CameraModel(name, width, height, k, np.asarray(d).ravel()[:5])
    return IntrinsicsResult(
        camera=camera, rms_px=float(rms),
        per_view_rms_px={v.name: float(e) for v, e in zip(views, per_view)},
        used=[v.name for v in views], skipped=skipped, coverage=cover,
        board_poses={v.name: (np.ravel(r), np.ravel(t))
                     for v, r, t in zip(views, rvecs, tvecs)},
        std_k=np.asarray(std_in).ravel()[:4])


def calibrate_images(frames, board, name: str = 'camera', max_views: int = 40,
                     min_move_px: float | None = None, **kwargs) -> IntrinsicsResult:
    """Detect, select and calibrate from an iterable of (name, image) pairs.

    All images must have the same size. kwargs go to :func:`calibrate_views`.
    """
    views, skipped, size = [], [], None
    for frame_name, image in frames:
        h, w = image.shape[:2]
        if size is None:
            size = (w, h)
        elif size != (w, h):
            raise CalibrationError(f'image {frame_name} is {w} x {h} px, the first was '
                                   f'{size[0]} x {size[1]}: use one camera mode')
        view = detect_board(image, board, frame_name)
        if view is None:
            skipped.append((frame_name, 'board not found'))
        else:
            views.append(view)
    if size is None:
        raise CalibrationError('no images')
    kept, not_kept = select_views(views, size[0], size[1], min_move_px, max_views)
    try:
        result = calibrate_views(kept, size[0], size[1], name, **kwargs)
    except CalibrationError as exc:
        found = len(views)
        raise CalibrationError(f'{exc} ({found} of {found + len(skipped)} images showed the '
                               f'board)') from exc
    result.skipped = skipped + not_kept + result.skipped
    return result


def undistortion_error_px(estimated: CameraModel, truth: CameraModel, step: int = 8,
                          margin_px: int = 0) -> float:
    """Largest difference (px) over the image (less a border of margin_px) between the
    undistorted positions that the two models give the same raw pixel (each with its own K):
    how far a corner undistorted with the calibration lands from where the true lens puts it.
    """
    u, v = np.meshgrid(np.arange(margin_px, truth.width - margin_px, step),
                       np.arange(margin_px, truth.height - margin_px, step))
    pixels = np.stack([u.ravel(), v.ravel()], axis=1).astype(float)
    diff = estimated.undistort_pixels(pixels) - truth.undistort_pixels(pixels)
    return float(np.max(np.linalg.norm(diff, axis=1)))
