"""calibrate_paper: the paper method's calibration (px/mm gains, the cameras' "0" points and
the rising gain of eq. 8) from a sweep through known heights and X/Y moves.

Two sources:
  --sim                     drive the MuJoCo platform through the sweep and detect its markers;
  --records sweep.yaml      a real platform's recorded sweep: the platform was driven by its own
                            controller to known leg extensions, and each camera saved an image:
                            ``records: [{leg_extensions_m: [6 numbers], images: {camera_a:
                            a.png, camera_b: ..., camera_c: ...}}, ...]`` (paths relative to
                            the YAML). Poses come from forward kinematics of the extensions.
``calibrate_paper --print-sweep`` lists the sweep's leg extensions to drive the platform to.
"""

from __future__ import annotations

import argparse
import os
import sys

from stewart_vision.yaml_files import read_yaml_mapping


def _records_from_file(platform, path, detector_config):
    """(plate pose, measurements) per record of a recorded sweep YAML; ValueError if bad."""
    from stewart_vision.calibration.extrinsics import plate_poses_from_extensions
    from stewart_vision.camera.sources import CameraSourceError, read_image_file
    from stewart_vision.detection.detector import detect_marker
    from stewart_vision.estimation.types import measurement_from_detection
    doc = read_yaml_mapping(path, 'sweep records')
    if not isinstance(doc.get('records'), list):
        raise ValueError(f'{path} needs a mapping with a list of records (see --help)')
    if not doc['records']:
        raise ValueError(f'{path} has no records')
    try:
        extensions = [rec['leg_extensions_m'] for rec in doc['records']]
        poses = plate_poses_from_extensions(platform, extensions)
    except (KeyError, TypeError) as exc:
        raise ValueError(f'{path}: every record needs leg_extensions_m ({exc!r})') from None
    base = os.path.dirname(os.path.abspath(path))
    records = []
    for i, (rec, pose) in enumerate(zip(doc['records'], poses)):
        meas = {}
        for cam in platform.cameras.names:
            try:
                image = read_image_file(os.path.join(base, rec['images'][cam]))
            except CameraSourceError as exc:
                raise ValueError(f'record {i}: {exc}') from None
            except (KeyError, TypeError):
                raise ValueError(f'record {i}: no image for {cam}') from None
            meas[cam] = measurement_from_detection(cam, detect_marker(image, detector_config))
        records.append((pose, meas))
    return records


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='calibrate_paper', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument('--sim', action='store_true', help='calibrate on the MuJoCo platform')
    src.add_argument('--records', help='YAML of a recorded sweep on a real platform')
    src.add_argument('--print-sweep', action='store_true',
                     help='print the sweep poses as leg extensions (m) and exit')
    parser.add_argument('--platform', default=None, help='platform description YAML')
    parser.add_argument('--width', type=int, default=640)
    parser.add_argument('--height', type=int, default=480)
    parser.add_argument('--output', '-o', default='paper_calibration.yaml')
    args = parser.parse_args(argv)
    from stewart_vision.geometry.kinematics import inverse_kinematics
    from stewart_vision.detection.config import DetectorConfig
    from stewart_vision.calibration.paper import (calibrate_paper_from_records,
                                                  calibrate_paper_method, simulation_measure_fn,
                                                  sweep_poses)
    from stewart_vision.geometry.platform import load_platform
    try:
        platform = load_platform(args.platform)
        if args.print_sweep:
            for pose in sweep_poses(platform):
                ext = inverse_kinematics(platform, pose).extensions_m[0]
                print(' '.join(f'{v:.9f}' for v in ext))
            return 0
        if args.sim:
            from stewart_vision.sim.simulation import PlatformSimulation
            with PlatformSimulation(platform, args.width, args.height) as sim:
                calibration = calibrate_paper_method(platform, simulation_measure_fn(sim))
            count = len(sweep_poses(platform))
        else:
            records = _records_from_file(platform, args.records, DetectorConfig())
            calibration = calibrate_paper_from_records(platform, records)
            count = len(records)
        calibration.save(args.output)
    except (ValueError, OSError) as exc:
        print(f'calibrate_paper: {exc}', file=sys.stderr)
        return 2
    print(f'calibrate_paper: {count} sweep poses fitted; wrote {args.output}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
