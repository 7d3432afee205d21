"""Every YAML file the package reads fails the same clear way: a ValueError naming the file,
never a yaml traceback."""

import pytest

from stewart_vision.camera.model import load_camera_info, load_extrinsics
from stewart_vision.estimation.paper import PaperCalibration
from stewart_vision.geometry.platform import load_platform

LOADERS = [load_platform, load_camera_info, load_extrinsics, PaperCalibration.load]


@pytest.mark.parametrize('loader', LOADERS, ids=lambda f: f.__qualname__)
@pytest.mark.parametrize('text, match', [('a: [1, 2\n', 'is not YAML'),
                                         ('- 1\n- 2\n', 'is not a YAML mapping'),
                                         (None, 'cannot read')])
def test_bad_yaml_files_are_one_line_errors(tmp_path, loader, text, match):
    path = tmp_path / 'file.yaml'
    if text is not None:
        path.write_text(text)
    with pytest.raises(ValueError, match=match) as err:
        loader(str(path))
    assert str(path) in str(err.value)
