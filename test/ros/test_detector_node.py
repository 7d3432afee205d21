"""The marker-detector node fed by the file backend: one marker message per image per camera,
with the image's header, corners where the camera projects the true marker, diagnostics."""

import time

import cv2
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PolygonStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image

from ros_helpers import Spinner
from stewart_vision.camera.model import save_camera_info
from stewart_vision.ros.camera import CameraNode
from stewart_vision.ros.conversions import stamp_to_ns
from stewart_vision.ros.qos import RESULT_QOS, SENSOR_QOS
from stewart_vision.ros.marker_detector import MarkerDetectorNode
from stewart_vision.geometry.platform import load_platform
from stewart_vision.sim.simulation import PlatformSimulation

W, H = 320, 240


def recorded_session(tmp_path, n=4):
    """Folders of rendered frames per camera, their camera_info files, and the true corners."""
    platform = load_platform()
    truth = {c: [] for c in platform.cameras.names}
    poses = platform.envelope.sample(np.random.default_rng(11), platform.home_pose, n)
    with PlatformSimulation(platform, W, H, supersample=2) as sim:
        for name in platform.cameras.names:
            (tmp_path / name).mkdir()
            save_camera_info(sim.camera_model(name), str(tmp_path / f'{name}.yaml'))
        for i, pose in enumerate(poses):
            sim.set_pose(pose)
            for index, name in enumerate(platform.cameras.names):
                cv2.imwrite(str(tmp_path / name / f'{i:03d}.png'), sim.render(name)[..., ::-1])
                truth[name].append(sim.camera_model(name).project(
                    platform.marker_corners_base(sim.plate_pose())[index]))
    return platform, truth


def test_one_marker_per_image_with_the_image_header(ros_context, tmp_path):
    platform, truth = recorded_session(tmp_path)
    cams = [CameraNode(camera_name=n, context=ros_context, parameter_overrides=[
        Parameter('camera_name', value=n), Parameter('backend', value='file'),
        Parameter('file.path', value=str(tmp_path / n)), Parameter('rate_hz', value=5.0),
        Parameter('camera_info_file', value=str(tmp_path / f'{n}.yaml'))])
        for n in platform.cameras.names]
    detector = MarkerDetectorNode(context=ros_context)
    probe = Node('probe', context=ros_context)
    images = {n: [] for n in platform.cameras.names}
    markers = {n: [] for n in platform.cameras.names}
    centroids = {n: [] for n in platform.cameras.names}
    diags = []
    for n in platform.cameras.names:
        probe.create_subscription(Image, f'/stewart/{n}/image_raw',
                                  lambda m, n=n: images[n].append(
                                      (stamp_to_ns(m.header.stamp), m.header.frame_id,
                                       int(np.frombuffer(m.data, np.uint8)[::97].sum()))),
                                  SENSOR_QOS)
        probe.create_subscription(PolygonStamped, f'/stewart/{n}/marker',
                                  lambda m, n=n: markers[n].append(m), RESULT_QOS)
        probe.create_subscription(PointStamped, f'/stewart/{n}/marker_centroid',
                                  lambda m, n=n: centroids[n].append(m), RESULT_QOS)
    probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    spin = Spinner(ros_context, [*cams, detector, probe])
    try:
        assert spin.wait_for(lambda: all(len(m) >= 8 for m in markers.values()), 30.0)
        time.sleep(1.2)       # one diagnostics period
    finally:
        spin.stop()
    for n in platform.cameras.names:
        image_stamps = {s for s, _, _ in images[n]}
        marker_stamps = [stamp_to_ns(m.header.stamp) for m in markers[n]]
        # Exactly one marker message per image stamp, each carrying the image's header.
        assert len(marker_stamps) == len(set(marker_stamps))
        assert set(marker_stamps) <= image_stamps
        assert len(set(marker_stamps)) >= len(image_stamps) - 2     # only the edges of the run
        assert all(m.header.frame_id == f'{n}_optical_frame' for m in markers[n])
        # Each polygon is one of the recorded frames' markers, to sub-pixel accuracy.
        for m in markers[n]:
            pts = np.array([[p.x, p.y] for p in m.polygon.points])
            assert pts.shape == (4, 2)
            best = min(np.sqrt(np.mean(np.sum((np.sort(pts, 0) - np.sort(t, 0)) ** 2, 1)))
                       for t in truth[n])
            assert best < 0.1
        # One centroid per marker from the first the probe was matched for (a topic nobody
        # has matched yet is not published, as DDS would drop it).
        centroid_stamps = [stamp_to_ns(c.header.stamp) for c in centroids[n]]
        assert centroid_stamps and centroid_stamps[0] in marker_stamps
        first = marker_stamps.index(centroid_stamps[0])
        assert first <= 2 and centroid_stamps == marker_stamps[first:]
        assert all(c.point.z > 1000 for c in centroids[n])                 # area, px^2
    statuses = [s for a in diags for s in a.status if 'marker_detector' in s.name]
    keys = {kv.key for s in statuses for kv in s.values}
    assert {'found', 'not_found', 'frames_dropped', 'detection_ms'} <= keys
    assert any(s.message == 'found' for s in statuses)


def test_frames_without_a_marker_give_empty_polygons_and_nan_centroids(ros_context, tmp_path):
    from stewart_vision.camera.rig import nominal_cameras
    (tmp_path / 'camera_a').mkdir()
    for i in range(3):
        cv2.imwrite(str(tmp_path / 'camera_a' / f'{i:03d}.png'), np.full((H, W, 3), 90, np.uint8))
    save_camera_info(nominal_cameras(load_platform(), W, H)['camera_a'],
                     str(tmp_path / 'camera_a.yaml'))
    cam = CameraNode(camera_name='camera_a', context=ros_context, parameter_overrides=[
        Parameter('camera_name', value='camera_a'), Parameter('backend', value='file'),
        Parameter('file.path', value=str(tmp_path / 'camera_a')),
        Parameter('camera_info_file', value=str(tmp_path / 'camera_a.yaml'))])
    detector = MarkerDetectorNode(context=ros_context, parameter_overrides=[
        Parameter('cameras', value=['camera_a'])])
    probe = Node('probe_empty', context=ros_context)
    markers, centroids = [], []
    probe.create_subscription(PolygonStamped, '/stewart/camera_a/marker', markers.append,
                              RESULT_QOS)
    probe.create_subscription(PointStamped, '/stewart/camera_a/marker_centroid',
                              centroids.append, RESULT_QOS)
    spin = Spinner(ros_context, [cam, detector, probe])
    try:
        assert spin.wait_for(lambda: len(markers) >= 3 and len(centroids) >= 3, 20.0)
    finally:
        spin.stop()
    assert all(len(m.polygon.points) == 0 for m in markers)
    assert all(np.isnan(c.point.x) and np.isnan(c.point.z) for c in centroids)
