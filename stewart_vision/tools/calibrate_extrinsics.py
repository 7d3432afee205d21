"""calibrate_extrinsics: each camera's pose in the base frame from its marker.

Drive the platform to known leg lengths (at least the home pose; better 10-20 poses over the
envelope), take one image per camera per pose, and run::

    calibrate_extrinsics --intrinsics camera_a=a.yaml camera_b=b.yaml camera_c=c.yaml \\
        --images camera_a=cap/camera_a camera_b=cap/camera_b camera_c=cap/camera_c \\
        --legs cap/legs.yaml -o extrinsics.yaml

Each ``--images`` entry is a folder of frames (name order) or a video; frame i was taken at the
i-th entry of the legs file. The legs file is YAML with one of
``extensions_m: [[Lb1..Lb6], ...]`` (what the leg controller takes) or
``lengths_m: [[L1..L6], ...]`` (joint to joint); without it every frame is the home pose.
The plate pose of each entry comes from forward kinematics.

With a chessboard lying on the top plate at a known place, ``--board-images`` adds its corners
(taken at the home pose) to each camera's fit: many points at known positions fix the tilt that
one head-on square cannot. ``--board 9x6 --square-mm 25 --board-pose X Y Z ROLL PITCH YAW``
give the board and its frame in the plate frame (m, rad; origin at the first inner corner, x
along a row, z into the board, so a board lying printed side up has roll = pi).

Exit codes: 0 written; 1 calibration failed or ambiguous (message says why); 2 usage error.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from stewart_vision.yaml_files import read_yaml_mapping

PROG = 'calibrate_extrinsics'


def _pairs(values, what):
    out = {}
    for v in values or []:
        name, sep, path = v.partition('=')
        if not sep or not name or not path:
            raise ValueError(f'{what} entries are NAME=PATH, got {v!r}')
        out[name] = path
    return out


def load_legs(path: str, platform) -> np.ndarray:
    """(N, 6) leg extensions (m) from a legs YAML (extensions_m or lengths_m)."""
    from stewart_vision.calibration import CalibrationError
    try:
        doc = read_yaml_mapping(path, 'legs file')
    except ValueError as exc:
        raise CalibrationError(str(exc)) from exc
    if not ({'extensions_m', 'lengths_m'} & set(doc)):
        raise CalibrationError(f'legs file {path!r} needs extensions_m or lengths_m: a list '
                               'of six leg values (m) per frame')
    try:
        if 'extensions_m' in doc:
            ext = np.array(doc['extensions_m'], dtype=float)
        else:
            ext = np.array(doc['lengths_m'], dtype=float) - platform.leg_offsets_m
        ext = np.atleast_2d(ext)
        if ext.ndim != 2 or ext.shape[1] != 6:
            raise ValueError(f'shape {ext.shape}')
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f'legs file {path!r}: need six values per frame ({exc})') from exc
    return ext


def _board(args):
    """(ChessboardSpec, T_plate_board) from the --board options; ValueError if incomplete."""
    from stewart_vision.calibration.board_scene import ChessboardSpec
    from stewart_vision.geometry.pose import Pose
    cols, sep, rows = args.board.lower().partition('x')
    if not sep or not cols.isdigit() or not rows.isdigit():
        raise ValueError(f'--board is COLSxROWS inner corners, e.g. 9x6, got {args.board!r}')
    if args.board_pose is None:
        raise ValueError('--board-images needs --board-pose X Y Z ROLL PITCH YAW (the board '
                         'frame in the plate frame, m and rad)')
    return ChessboardSpec(int(cols), int(rows), args.square_mm / 1000.0), \
        Pose.from_rpy(*args.board_pose)


def _board_observations(platform, board, path):
    """Observations of the board on the plate (home pose) in each frame of ``path``."""
    from stewart_vision.calibration import iter_frames
    from stewart_vision.calibration.extrinsics import board_observation
    from stewart_vision.calibration.intrinsics import find_chessboard
    spec, t_plate_board = board
    obs, skipped = [], []
    for name, image in iter_frames(path):
        corners = find_chessboard(image, spec)
        if corners is None:
            skipped.append((name, 'chessboard not found'))
            continue
        obs.append(board_observation(platform.home_pose, t_plate_board, spec.object_points(),
                                     corners, f'board {name}'))
    return obs, skipped


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, description='Find each camera\'s pose in the base frame from images of '
        'its marker at known leg lengths; writes the extrinsics YAML the estimator loads.')
    p.add_argument('--intrinsics', nargs='+', metavar='NAME=YAML', required=True,
                   help='camera_calibration_parsers YAML per camera (calibrate_intrinsics)')
    p.add_argument('--images', nargs='+', metavar='NAME=PATH', required=True,
                   help='folder of frames or a video per camera')
    p.add_argument('--legs', help='YAML of leg extensions_m or lengths_m, one per frame '
                   '(default: every frame at the home pose)')
    p.add_argument('--platform', help='platform description YAML (default: the shipped one)')
    p.add_argument('--prior', help='extrinsics YAML of rough poses to resolve ambiguities '
                   '(default: the designed rig)')
    p.add_argument('--board-images', nargs='+', metavar='NAME=PATH',
                   help='frames of a chessboard lying on the plate, at the home pose')
    p.add_argument('--board', default='9x6', help='chessboard inner corners COLSxROWS')
    p.add_argument('--square-mm', type=float, default=25.0, help='chessboard square (mm)')
    p.add_argument('--board-pose', nargs=6, type=float, metavar=('X', 'Y', 'Z', 'R', 'P', 'YAW'),
                   help='board frame in the plate frame (m, rad)')
    p.add_argument('--max-rms-px', type=float, default=1.0,
                   help='fail when a camera\'s residual RMS is above this')
    p.add_argument('-o', '--output', required=True, help='extrinsics YAML to write')
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from stewart_vision.calibration import CalibrationError, iter_frames
    from stewart_vision.calibration.extrinsics import (estimate_camera_pose, home_extensions,
                                                       observations_from_images,
                                                       plate_poses_from_extensions)
    from stewart_vision.camera.model import extrinsics_to_yaml, load_camera_info, load_extrinsics
    from stewart_vision.camera.rig import nominal_camera_poses
    from stewart_vision.geometry.platform import load_platform

    def fail(code, message):
        print(f'{PROG}: error: {message}', file=sys.stderr)
        return code

    try:
        intrinsics = _pairs(args.intrinsics, '--intrinsics')
        images = _pairs(args.images, '--images')
        board_images = _pairs(args.board_images, '--board-images')
        board = _board(args) if board_images else None
    except ValueError as exc:
        return fail(2, str(exc))
    for path in [*intrinsics.values(), *images.values(), *board_images.values(), args.legs,
                 args.prior, args.platform]:
        if path and not os.path.exists(path):
            return fail(2, f'input {path!r} does not exist')
    if not os.path.isdir(os.path.dirname(os.path.abspath(args.output))):
        return fail(2, f'folder of {args.output!r} does not exist')
    try:
        platform = load_platform(args.platform)
    except ValueError as exc:
        return fail(2, str(exc))
    names = list(platform.cameras.names)
    unknown = sorted(set(images) - set(names))
    if unknown:
        return fail(2, f'unknown camera(s) {unknown}; the platform has {names}')
    missing = sorted(set(images) - set(intrinsics))
    if missing:
        return fail(2, f'no --intrinsics for {missing}')
    try:
        prior = load_extrinsics(args.prior) if args.prior else nominal_camera_poses(platform)
        extensions = load_legs(args.legs, platform) if args.legs else \
            home_extensions(platform)[None, :]
        plate_poses = plate_poses_from_extensions(platform, extensions)
        results, failed = {}, []
        for name in names:
            if name not in images:
                continue
            camera = load_camera_info(intrinsics[name], name)
            frames = iter_frames(images[name])
            obs, skipped = observations_from_images(
                platform, camera, names.index(name), frames, plate_poses)
            if name in board_images:
                board_obs, board_skipped = _board_observations(
                    platform, board, board_images[name])
                obs += board_obs
                skipped += board_skipped
            for frame, why in skipped:
                print(f'  {name} {frame}: {why}')
            result = estimate_camera_pose(camera, obs, prior.get(name), name)
            print(result.summary())
            if result.rms_px > args.max_rms_px:
                failed.append(f'{name}: residual RMS {result.rms_px:.2f} px > '
                              f'{args.max_rms_px:g} px (wrong intrinsics or leg lengths?)')
            results[name] = result
    except (CalibrationError, ValueError) as exc:
        return fail(1, str(exc))
    try:
        with open(args.output, 'w', encoding='utf-8') as f:
            f.write(extrinsics_to_yaml({n: r.pose for n, r in results.items()}))
    except OSError as exc:
        return fail(2, f'cannot write {args.output!r}: {exc.strerror}')
    print(f'wrote {args.output}')
    if failed:
        return fail(1, '; '.join(failed))
    if any(r.ambiguous for r in results.values()):
        print(f'{PROG}: warning: some poses were ambiguous (see above); the designed rig '
              'chose', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
