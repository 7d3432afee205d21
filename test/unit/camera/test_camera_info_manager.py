"""camera_info_manager's conventions in the core (stewart_vision.camera.info_manager): URL
resolution, the calibration a camera starts with, checking and saving a new one. The saved
file is read back with the package's camera_calibration_parsers reader and by plain YAML."""

import os

import numpy as np
import pytest
import yaml

from stewart_vision.camera.info_manager import (CameraInfoUrlError, load_calibration,
                                                new_calibration_problem, resolve_url,
                                                save_calibration, calibration_from_fields)
from stewart_vision.camera.model import CameraModel, load_camera_info, save_camera_info

K = [[500.0, 0, 319.5], [0, 501.0, 239.5], [0, 0, 1]]


def camera(name='camera_a', fx=500.0):
    k = np.array(K)
    k[0, 0] = fx
    return CameraModel(name, 640, 480, k, [-0.1, 0.01, 0, 0, 0])


def share_of(packages):
    def share(pkg):
        if pkg not in packages:
            raise LookupError(f'package {pkg!r} not found')
        return packages[pkg]
    return share


def test_urls_resolve_as_camera_info_manager_resolves_them(tmp_path):
    env = {'HOME': str(tmp_path)}
    default = resolve_url('', 'camera_b', env=env)
    assert default.kind == 'default' and default.writable
    assert default.path == tmp_path / '.ros' / 'camera_info' / 'camera_b.yaml'
    assert resolve_url('', 'cam', env={'HOME': '/x', 'ROS_HOME': str(tmp_path)}).path == \
        tmp_path / 'camera_info' / 'cam.yaml'
    f = resolve_url('file:///data/calib/${NAME}.yaml', 'camera_c', env=env)
    assert (f.kind, f.path) == ('file', tmp_path.__class__('/data/calib/camera_c.yaml'))
    p = resolve_url('package://stewart_vision/config/a.yaml', 'camera_a',
                    share_of({'stewart_vision': '/opt/share/stewart_vision'}), env)
    assert p.kind == 'package' and not p.writable
    assert str(p.path) == '/opt/share/stewart_vision/config/a.yaml'


@pytest.mark.parametrize('url, says', [
    ('http://example.com/a.yaml', 'is not one of'),
    ('/abs/path.yaml', 'is not one of'),
    ('file://relative/a.yaml', 'absolute path'),
    ('file:///a/calibration.ini', '.yaml'),
    ('package://', 'package://<package>/<path>.yaml'),
    ('package://stewart_vision', 'package://<package>/<path>.yaml'),
    ('package://no_such_pkg/a.yaml', "package 'no_such_pkg' is not installed"),
])
def test_a_malformed_url_is_one_line_saying_what_is_accepted(url, says):
    with pytest.raises(CameraInfoUrlError) as err:
        resolve_url(url, 'camera_a', share_of({}), {'HOME': '/tmp'})
    assert says in str(err.value) and '\n' not in str(err.value)


def test_the_url_file_comes_first_then_camera_info_file(tmp_path):
    fallback = tmp_path / 'fallback.yaml'
    save_camera_info(camera(fx=700.0), str(fallback))
    where = resolve_url('', 'camera_a', env={'HOME': str(tmp_path)})
    got, origin = load_calibration(where, 'camera_a', str(fallback))
    assert origin == 'file' and got.k[0, 0] == 700.0
    assert load_calibration(where, 'camera_a', '') == (None, '')
    where.path.parent.mkdir(parents=True)
    save_camera_info(camera(fx=600.0), str(where.path))
    got, origin = load_calibration(where, 'camera_a', str(fallback))
    assert origin == 'default' and got.k[0, 0] == 600.0
    explicit = resolve_url(f'file://{fallback}', 'camera_a')
    assert load_calibration(explicit, 'camera_a')[1] == 'url'
    missing = resolve_url('package://p/none.yaml', 'camera_a', share_of({'p': str(tmp_path)}))
    with pytest.raises(ValueError, match='does not exist'):
        load_calibration(missing, 'camera_a', str(fallback))


def test_save_writes_camera_calibration_parsers_yaml_and_creates_the_default_folder(tmp_path):
    where = resolve_url('', 'camera_a', env={'HOME': str(tmp_path)})
    new = calibration_from_fields(camera(), [612.0, 0, 320.0, 0, 613.0, 241.0, 0, 0, 1],
                                  [-0.2, 0.03, 0.001, 0.0, 0.0])
    assert save_calibration(where, new) is None
    doc = yaml.safe_load(where.path.read_text())
    assert doc['image_width'] == 640 and doc['image_height'] == 480
    assert doc['camera_matrix'] == {'rows': 3, 'cols': 3, 'data': [612.0, 0, 320.0, 0, 613.0,
                                                                   241.0, 0, 0, 1]}
    assert doc['distortion_model'] == 'plumb_bob'
    assert doc['distortion_coefficients']['data'] == [-0.2, 0.03, 0.001, 0.0, 0.0]
    back = load_camera_info(str(where.path))
    assert np.array_equal(back.k, new.k) and np.array_equal(back.d, new.d)
    assert [p.name for p in where.path.parent.iterdir()] == ['camera_a.yaml']   # no temp left


def test_save_says_why_it_cannot_write(tmp_path):
    # A folder that cannot be made (a file is in the way: refused even to root), and one
    # without write permission (when not root).
    (tmp_path / 'plain_file').write_text('x')
    why = save_calibration(resolve_url(f'file://{tmp_path}/plain_file/a.yaml', 'a'), camera())
    assert why and why.startswith('cannot write') and '\n' not in why, why
    if os.geteuid() != 0:
        ro = tmp_path / 'ro'
        ro.mkdir()
        ro.chmod(0o500)
        try:
            why = save_calibration(resolve_url(f'file://{ro}/a.yaml', 'a'), camera())
            assert why and 'ermission' in why and not (ro / 'a.yaml').exists()
        finally:
            ro.chmod(0o700)
    pkg = resolve_url('package://p/a.yaml', 'a', share_of({'p': str(tmp_path)}))
    why = save_calibration(pkg, camera())
    assert 'read-only' in why and not (tmp_path / 'a.yaml').exists()


@pytest.mark.parametrize('change, says', [
    (dict(k=[np.nan, 0, 320, 0, 500, 240, 0, 0, 1]), 'finite'),
    (dict(k=[-500, 0, 320, 0, 500, 240, 0, 0, 1]), 'fx, fy > 0'),
    (dict(k=[500, 0, 320, 0, 500, 240]), '9 finite numbers'),
    (dict(width=320, height=240), 'not the image size 640x480'),
    (dict(d=[0.1, 0.0, 0.0]), 'D must have 0, 4, 5 or 8'),
    (dict(d=[0.1, 0, 0, 0, 0, 0.2, 0, 0]), 'five coefficients'),
    (dict(model='equidistant'), 'not plumb_bob'),
])
def test_a_new_calibration_that_is_not_a_usable_lens_is_refused(change, says):
    fields = dict(width=640, height=480, k=[500, 0, 320, 0, 500, 240, 0, 0, 1],
                  d=[-0.1, 0.01, 0, 0, 0], model='plumb_bob')
    assert new_calibration_problem(fields['width'], fields['height'], fields['k'],
                                   fields['d'], fields['model'], camera()) is None
    fields.update(change)
    why = new_calibration_problem(fields['width'], fields['height'], fields['k'], fields['d'],
                                  fields['model'], camera())
    assert why and says in why, why
