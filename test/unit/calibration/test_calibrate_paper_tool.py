"""calibrate_paper: the paper method's calibration from a sim sweep or a recorded real sweep."""

import cv2
import numpy as np
import yaml

from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.calibration.paper import sweep_poses
from stewart_vision.estimation.paper import PaperCalibration
from stewart_vision.geometry.platform import load_platform
from stewart_vision.estimation.methods import make_estimator
from stewart_vision.estimation.types import synthetic_measurements
from stewart_vision.sim.simulation import PlatformSimulation
from stewart_vision.tools import calibrate_paper

W, H = 320, 240


def test_a_recorded_sweep_gives_a_working_calibration(tmp_path, capsys):
    """The real-platform path: leg extensions from --print-sweep, one image per camera at
    each, listed in a YAML; the fitted calibration then estimates poses."""
    platform = load_platform()
    assert calibrate_paper.main(['--print-sweep']) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    extensions = np.array([[float(v) for v in line.split()] for line in lines])
    assert extensions.shape == (len(sweep_poses(platform)), 6)
    records = []
    with PlatformSimulation(platform, W, H) as sim:
        cameras = sim.cameras()
        for i, ext in enumerate(extensions):
            # The platform's own controller drives the legs; FK gives the pose the tool uses.
            from stewart_vision.geometry.kinematics import forward_kinematics
            sim.set_pose(forward_kinematics(platform, ext + platform.leg_offsets_m).pose)
            images = {}
            for name in platform.cameras.names:
                path = tmp_path / f'{name}_{i:03d}.png'
                cv2.imwrite(str(path), sim.render(name)[..., ::-1])
                images[name] = path.name
            records.append({'leg_extensions_m': ext.tolist(), 'images': images})
    (tmp_path / 'sweep.yaml').write_text(yaml.safe_dump({'records': records}))
    out = tmp_path / 'paper.yaml'
    assert calibrate_paper.main(['--records', str(tmp_path / 'sweep.yaml'),
                                 '-o', str(out)]) == 0
    calibration = PaperCalibration.load(str(out))
    estimator = make_estimator('paper', platform, cameras, paper_calibration_file=str(out))
    assert tuple(calibration.cameras) == platform.cameras.names
    rng = np.random.default_rng(5)
    errors = []
    for pose in platform.envelope.sample(rng, platform.home_pose, 10, fraction=0.5):
        est = estimator.estimate(synthetic_measurements(platform, cameras, pose))
        assert est.valid, est.reason
        errors.append(inverse_kinematics(platform, est.pose).extensions_m[0] -
                      inverse_kinematics(platform, pose).extensions_m[0])
    # The paper method's own accuracy (docs/performance.md): 0.08 mm RMS on the legs at 1280x960.
    assert np.sqrt(np.mean(np.square(errors))) < 0.5e-3


def test_bad_inputs_are_one_line_and_exit_2(tmp_path, capsys):
    assert calibrate_paper.main(['--records', str(tmp_path / 'missing.yaml'),
                                 '-o', str(tmp_path / 'x.yaml')]) == 2
    err = capsys.readouterr().err
    assert err.startswith('calibrate_paper:') and 'Traceback' not in err
    (tmp_path / 'empty.yaml').write_text('records: []\n')
    assert calibrate_paper.main(['--records', str(tmp_path / 'empty.yaml'),
                                 '-o', str(tmp_path / 'x.yaml')]) == 2
    assert 'no records' in capsys.readouterr().err


def test_malformed_sweep_files_are_one_line_and_exit_2(tmp_path, capsys):
    for name, text in (('broken.yaml', 'records: [\n'), ('list.yaml', '- 1\n- 2\n'),
                       ('nolegs.yaml', 'records: [{images: {}}]\n')):
        (tmp_path / name).write_text(text)
        assert calibrate_paper.main(['--records', str(tmp_path / name),
                                     '-o', str(tmp_path / 'x.yaml')]) == 2, name
        err = capsys.readouterr().err
        assert err.startswith('calibrate_paper:') and 'Traceback' not in err, err
