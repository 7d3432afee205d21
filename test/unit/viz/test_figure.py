"""The platform figure: the committed PNG is what the code draws from the description today, it
numbers the legs as the IK does, and the numbering sentence of docs/platform.md says the same
(the README shows the figure)."""

import os

import matplotlib.image
import numpy as np
import pytest

from repo_paths import ROOT
from stewart_vision.geometry.kinematics import inverse_kinematics
from stewart_vision.geometry.platform import LEG_TO_UPPER_JOINT
from stewart_vision.geometry.pose import Pose
from stewart_vision.viz.figure import DPI, SIZE_IN, draw_platform, figure_layout

COMMITTED = os.path.join(ROOT, 'docs', 'platform.png')
NUMBERING = ('of each pair the odd-numbered leg (1, 3, 5) has its lower joint 40° clockwise '
             'of its upper joint seen from above, the even-numbered leg (2, 4, 6) 40° '
             'counter-clockwise')


def test_the_committed_figure_is_the_one_the_code_draws(tmp_path, platform):
    out = tmp_path / 'platform.png'
    draw_platform(platform, str(out))
    new, old = matplotlib.image.imread(out), matplotlib.image.imread(COMMITTED)
    assert new.shape == old.shape == (SIZE_IN * DPI, SIZE_IN * DPI, 4)
    assert np.mean(np.abs(new - old)) < 1e-3, \
        'docs/platform.png is stale: python -m stewart_vision.viz.figure docs/platform.png'
    assert os.path.getsize(COMMITTED) < 200_000
    assert len(np.unique(new.reshape(-1, 4), axis=0)) > 20


def test_the_figure_numbers_the_legs_as_the_ik_does(platform):
    layout = figure_layout(platform)
    pose = Pose.from_rpy(0.012, -0.02, 0.26, 0.07, -0.05, 0.1)
    ik = inverse_kinematics(platform, pose).lengths_m[0]
    home = platform.home_pose.inverse()
    for n, leg in layout['legs'].items():
        # The figure's leg n joins these two joints: its length at any pose is IK leg n.
        lower = np.array([*leg['lower'], 0.0])
        upper_home = np.array([*leg['upper'], platform.home_height_m])
        upper = pose.transform(home.transform(upper_home[None]))[0]
        assert np.linalg.norm(upper - lower) == pytest.approx(ik[n - 1], abs=1e-12)
        # Its number sits by its own lower joint.
        d = [np.linalg.norm(leg['label'] - other['lower']) for other in layout['legs'].values()]
        assert int(np.argmin(d)) == n - 1 and d[n - 1] < 0.04
        joint = 'ABC'[LEG_TO_UPPER_JOINT[n - 1]]
        np.testing.assert_allclose(leg['upper'], layout['upper_joints'][joint], atol=1e-12)


def words(*parts):
    return ' '.join(open(os.path.join(ROOT, *parts), encoding='utf-8').read().split())


def test_the_numbering_sentence_matches_the_geometry(platform):
    text = words('docs', 'platform.md')
    assert NUMBERING in text
    assert '](platform.png)' in text
    assert '](docs/platform.png)' in words('README.md')
    for n in range(1, 7):
        upper = platform.upper_joints_plate[LEG_TO_UPPER_JOINT[n - 1]]
        lower = platform.lower_joints_base[n - 1]
        # Signed angle from the upper joint's direction to the lower joint's, about +z (up):
        # negative = clockwise seen from above.
        turn = np.degrees(np.arctan2(np.cross(upper[:2], lower[:2]), np.dot(upper[:2],
                                                                            lower[:2])))
        assert turn == pytest.approx(-40.0 if n % 2 else 40.0, abs=1e-9), (n, turn)
