"""The view's scene core against the IK, and the Foxglove layout file it ships."""

import json

import numpy as np
import pytest

from foxglove_layout_topics import LAYOUT, layout_topics
from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.geometry.platform import LEG_NAMES, load_platform
from stewart_vision.geometry.pose import Pose
from stewart_vision.viz.scene import (OUT_OF_STROKE_RGBA, platform_scene, stroke_colour,
                                      stroke_use)

PLATFORM = load_platform()


def entity(entities, name):
    return next(e for e in entities if e.id == name)


def test_leg_lines_join_the_joints_ik_uses_and_are_coloured_by_stroke_use(cameras):
    pose = Pose.from_rpy(0.01, -0.015, 0.26, 0.05, -0.03, 0.08)
    ik = inverse_kinematics(PLATFORM, pose)
    scene = platform_scene(PLATFORM, pose, cameras)
    for i, name in enumerate(LEG_NAMES):
        line = entity(scene, name).primitives[0]
        lower, upper = line.points
        np.testing.assert_allclose(lower, PLATFORM.lower_joints_base[i], atol=1e-12)
        assert np.linalg.norm(upper - lower) == pytest.approx(ik.lengths_m[0, i], abs=1e-12)
        use = (ik.extensions_m[0, i] - PLATFORM.stroke_m[0]) / np.diff(PLATFORM.stroke_m)[0]
        assert line.rgba == stroke_colour(use)
        assert entity(scene, name).primitives[1].text.startswith(f'{i + 1} ')
    plate = entity(scene, 'plate').primitives[0]
    np.testing.assert_allclose(plate.pose.matrix(), pose.matrix(), atol=1e-12)
    assert {'camera_a', 'camera_b', 'camera_c', 'base', 'axes'} <= {e.id for e in scene}


def test_stroke_colours_run_blue_green_red_and_flag_legs_outside_the_stroke():
    lo, hi = PLATFORM.stroke_m
    use = stroke_use(PLATFORM, [lo, (lo + hi) / 2, hi, hi + 0.01, lo - 0.01, np.nan])
    np.testing.assert_allclose(use[:5], [0, 0.5, 1, 1 + 0.01 / (hi - lo), -0.01 / (hi - lo)])
    blue, green, red = (stroke_colour(u) for u in use[:3])
    assert blue[2] > max(blue[:2]) and green[1] > max(green[0], green[2]) and \
        red[0] > max(red[1:3])
    assert [stroke_colour(u) for u in use[3:]] == [OUT_OF_STROKE_RGBA] * 3


def test_frustum_corners_project_to_the_image_corners(cameras):
    from stewart_vision.viz.scene import camera_frustum_points
    cam = cameras['camera_b']
    pts = camera_frustum_points(cam)
    corners = pts[1::4]
    np.testing.assert_allclose(cam.project(corners),
                               [[0, 0], [cam.width, 0], [cam.width, cam.height],
                                [0, cam.height]], atol=1e-6)


def test_the_layout_file_is_generated_and_shows_scene_images_and_plots():
    from stewart_vision.viz.foxglove_layout import layout_json
    assert open(LAYOUT, encoding='utf-8').read() == layout_json(PLATFORM.cameras.names), \
        'run: python -m stewart_vision.viz.foxglove_layout config/foxglove_layout.json'
    layout = json.loads(layout_json(PLATFORM.cameras.names))
    kinds = {k.split('!')[0] for k in layout['configById']}
    assert kinds == {'3D', 'Image', 'Plot'}
    assert {'/scene', '/legs', '/latency', '/camera_a/image'} <= layout_topics(layout)

    def panels(node):
        return [node] if isinstance(node, str) else panels(node['first']) + \
            panels(node['second'])
    assert sorted(panels(layout['layout'])) == sorted(layout['configById'])
