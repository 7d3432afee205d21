"""One source for every default: the node specs agree with the core's config dataclasses and
with the platform description, and the pipeline honours platform_file."""

import dataclasses

import pytest

from stewart_vision.detection.config import DetectorConfig
from stewart_vision.estimation.multiview import MultiviewConfig
from stewart_vision.geometry.platform import load_platform
from stewart_vision.ros import marker_detector, monitor, pose_estimator
from stewart_vision.ros.node_specs import all_specs
from stewart_vision.ros.node_specs import check_camera_names


def spec_defaults(specs):
    return {p.name: p.default for p in specs}


def test_detector_specs_are_the_detector_config_defaults():
    specs = spec_defaults(marker_detector.SPECS)
    config = DetectorConfig()
    tunable = [n for n in specs if n.startswith('detector.')]
    assert tunable
    for name in tunable:
        field = name.split('.', 1)[1]
        want = getattr(config, field)
        got = specs[name]
        assert (tuple(got) if isinstance(got, (list, tuple)) else got) == \
            (tuple(want) if isinstance(want, (list, tuple)) else want), name


def test_multiview_specs_are_the_multiview_config_defaults():
    specs = spec_defaults(pose_estimator.SPECS)
    fields = {f.name: f.default for f in dataclasses.fields(MultiviewConfig)}
    shared = set(specs) & set(fields)
    assert shared >= {'min_markers', 'max_rms_residual_px', 'corner_noise_px'}
    for name in shared:
        assert specs[name] == fields[name], name


def test_camera_names_default_to_the_platform_description():
    names = load_platform().cameras.names
    for specs in (marker_detector.SPECS, pose_estimator.SPECS, monitor.SPECS):
        assert tuple(spec_defaults(specs)['cameras']) == tuple(names)
    # Every node that reads a platform description declares the same parameter.
    with_platform = [n for n, s in all_specs().items() if 'platform_file' in spec_defaults(s)]
    assert set(with_platform) >= {'sim', 'camera_a', 'pose_estimator', 'inverse_kinematics'}


def test_camera_names_are_checked_against_the_platform():
    platform = load_platform()
    assert check_camera_names(['camera_b'], platform) == ('camera_b',)
    with pytest.raises(ValueError, match="camera_z.*not in the platform description"):
        check_camera_names(['camera_z'], platform)
    with pytest.raises(ValueError, match='at least one camera'):
        check_camera_names([], platform)
    with pytest.raises(ValueError, match='in order'):
        check_camera_names(['camera_b', 'camera_a', 'camera_c'], platform, exact=True)


def test_pipeline_uses_the_given_platform_file(ros_context, tmp_path):
    """A platform description whose cameras have other names: the pipeline builds its camera
    nodes from it (it used to load the shipped one whatever platform_file said)."""
    from types import SimpleNamespace
    import yaml
    from rclpy.parameter import Parameter
    from stewart_vision.geometry.platform import default_platform_file
    from stewart_vision.ros.pipeline import build_nodes
    doc = yaml.safe_load(open(default_platform_file(), encoding='utf-8'))
    doc['cameras']['names'] = ['cam_left', 'cam_mid', 'cam_right']
    path = tmp_path / 'platform.yaml'
    path.write_text(yaml.safe_dump(doc))
    opts = SimpleNamespace(no_sim=True, closed_loop=False, quiet=True)
    overrides = [Parameter('platform_file', value=str(path)),
                 Parameter('cameras', value=['cam_left', 'cam_mid', 'cam_right']),
                 Parameter('backend', value='mujoco'), Parameter('width', value=64),
                 Parameter('height', value=48)]
    nodes = build_nodes(opts, context=ros_context, overrides=overrides)
    try:
        names = {n.get_name() for n in nodes}
        assert {'cam_left', 'cam_mid', 'cam_right'} <= names
        estimator = next(n for n in nodes if n.get_name() == 'pose_estimator')
        assert estimator.platform.source == str(path)
    finally:
        for n in nodes:
            n.destroy_node()
