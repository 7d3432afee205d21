import numpy as np
import pytest

from stewart_vision.camera.model import (CameraModel, extrinsics_to_yaml, intrinsics_from_fovy,
                                         load_camera_info, load_extrinsics, save_camera_info)
from stewart_vision.geometry.pose import Pose

K = intrinsics_from_fovy(640, 480, np.radians(50))


def test_distortion_round_trip_and_projection():
    cam = CameraModel('c', 640, 480, K, [-0.28, 0.09, 0.001, -0.0005, 0.0])
    rng = np.random.default_rng(0)
    px = rng.uniform([20, 20], [620, 460], (50, 2))
    ideal = cam.undistort_pixels(px)
    assert np.allclose(cam.distort_pixels(ideal), px, atol=1e-6)
    # project() of a point on the ray through an undistorted pixel lands on the pixel.
    rays = cam.pixels_to_rays(px)
    assert np.allclose(cam.project_optical(rays * 0.3), px, atol=1e-6)


def test_calibration_files_round_trip(tmp_path):
    cam = CameraModel('camera_b', 640, 480, K, [0.1, -0.02, 0, 0, 0.003])
    save_camera_info(cam, str(tmp_path / 'c.yaml'))
    back = load_camera_info(str(tmp_path / 'c.yaml'))
    assert back.name == 'camera_b' and np.allclose(back.k, K) and np.allclose(back.d, cam.d)
    poses = {'camera_a': Pose.from_rpy(0.1, 0.2, 0.45, 3.1, 0.01, 0.5)}
    (tmp_path / 'e.yaml').write_text(extrinsics_to_yaml(poses))
    assert np.allclose(load_extrinsics(str(tmp_path / 'e.yaml'))['camera_a'].matrix(),
                       poses['camera_a'].matrix())
    (tmp_path / 'bad.yaml').write_text('image_width: 3\n')
    with pytest.raises(ValueError, match='camera_calibration_parsers'):
        load_camera_info(str(tmp_path / 'bad.yaml'))
    with pytest.raises(ValueError, match='cannot read'):
        load_camera_info(str(tmp_path / 'missing.yaml'))


def test_plumb_bob_matches_opencv_and_its_jacobian_matches_finite_differences():
    import cv2
    from stewart_vision.camera.model import plumb_bob
    d = np.array([-0.28, 0.09, 0.001, -0.0005, 0.002])
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-0.5, 0.5, (40, 2)), np.ones(40)])
    want, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), np.eye(3), d)
    xd, yd, jd = plumb_bob(pts[:, 0], pts[:, 1], d, jacobian=True)
    assert np.allclose(np.column_stack([xd, yd]), want.reshape(-1, 2), atol=1e-12)
    e = 1e-7
    for axis in (0, 1):
        step = np.zeros(2)
        step[axis] = e
        xp, yp = plumb_bob(pts[:, 0] + step[0], pts[:, 1] + step[1], d)
        xm, ym = plumb_bob(pts[:, 0] - step[0], pts[:, 1] - step[1], d)
        numeric = np.column_stack([xp - xm, yp - ym]) / (2 * e)
        assert np.allclose(jd[:, :, axis], numeric, atol=1e-7)


def test_the_multiview_kernel_distorts_as_plumb_bob_does():
    """The numba kernel writes the plumb_bob formula a second time (it cannot call numpy code
    per point); camera/model.py's plumb_bob is the reference, and the two must agree, the
    distortion and its Jacobian, on random points and coefficients."""
    from stewart_vision.camera.model import plumb_bob
    from stewart_vision.estimation.multiview_kernels import _pixel
    rng = np.random.default_rng(7)
    eye, zero = np.eye(3), np.zeros(3)
    k, cc = np.eye(2), np.zeros(2)
    for _ in range(20):
        d = np.concatenate([rng.uniform(-0.4, 0.4, 2), rng.uniform(-0.01, 0.01, 2),
                            rng.uniform(-0.1, 0.1, 1)])
        xy = rng.uniform(-0.6, 0.6, (25, 2))
        px, q = np.empty((len(xy), 2)), np.empty((2, 3))
        jac = np.empty((len(xy), 2, 2))
        for i, (x, y) in enumerate(xy):
            # identity rotation and intrinsics, z = 1: px is (xd, yd), q[:, :2] d(xd, yd)/d(x, y)
            _pixel(eye, zero, k, cc, d, True, x, y, 1.0, px, i, q, True)
            jac[i] = q[:, :2]
        xd, yd, jd = plumb_bob(xy[:, 0], xy[:, 1], d, jacobian=True)
        assert np.abs(px - np.column_stack([xd, yd])).max() < 1e-12
        assert np.abs(jac - jd).max() < 1e-12


def test_the_frame_sources_share_one_interface(tmp_path):
    """The camera node's v4l2, file and bag backends read their sources through
    camera.sources.Source: next_frame (with its stamp), camera_info, close."""
    from stewart_vision.camera.rig import nominal_cameras
    from stewart_vision.camera.sources import (FileSource, Frame, Source, V4l2Source,
                                               camera_from_files)
    from stewart_vision.geometry.platform import load_platform
    from stewart_vision.recording.replay import BagSource
    for cls in (FileSource, V4l2Source, BagSource):
        assert issubclass(cls, Source), cls
    camera = nominal_cameras(load_platform(), 32, 24)['camera_a']
    save_camera_info(camera, str(tmp_path / 'a.yaml'))
    camera = camera_from_files('camera_a', str(tmp_path / 'a.yaml'))
    for i in range(2):
        np.save(tmp_path / f'{i}.npy', np.full((24, 32, 3), i, np.uint8))
    source = FileSource(str(tmp_path), loop=False, camera=camera)
    frames = [source.next_frame(), source.next_frame(), source.next_frame()]
    source.close()
    assert [type(f) for f in frames] == [Frame, Frame, type(None)]
    assert [int(f.image[0, 0, 0]) for f in frames[:2]] == [0, 1]
    assert frames[0].stamp_ns is None and source.camera_info() is camera
