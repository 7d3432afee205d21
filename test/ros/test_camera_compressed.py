"""The camera node's ``<camera>/image_raw/compressed`` through the ROS graph (file backend,
real DDS on loopback): JPEGs that decode to the published raw image of the same stamp, encoded
only while someone subscribes, and a device's own JPEG bytes passed through unchanged."""

import cv2
import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CompressedImage, Image

from ros_helpers import Spinner
from stewart_vision.camera.model import save_camera_info
from stewart_vision.camera.rig import nominal_cameras
from stewart_vision.detection.synthetic import render_marker
from stewart_vision.geometry.platform import load_platform
from stewart_vision.recording.image_codec import decode
from stewart_vision.ros.camera import CameraNode
from stewart_vision.ros.conversions import msg_to_image, ns_to_stamp, stamp_to_ns
from stewart_vision.ros.qos import SENSOR_QOS

W, H = 160, 120


def file_camera(ctx, tmp_path, **extra):
    """A file-backend camera_a replaying three marker renders (PNG) at 20 Hz."""
    for i in range(3):
        img = render_marker(W, H, np.array([[40, 30], [110, 35], [105, 90], [45, 85]]) + i)
        cv2.imwrite(str(tmp_path / f'{i:03d}.png'), img[..., ::-1])
    info = tmp_path / 'cam.yaml'
    save_camera_info(nominal_cameras(load_platform(), W, H)['camera_a'], str(info))
    params = dict(camera_name='camera_a', width=W, height=H, backend='file', rate_hz=20.0,
                  camera_info_file=str(info), **{'file.path': str(tmp_path)})
    params.update(extra)
    return CameraNode(camera_name='camera_a', context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])


def test_compressed_images_are_the_raw_images_and_are_encoded_only_when_subscribed(
        ros_context, tmp_path):
    cam = file_camera(ros_context, tmp_path)
    probe = Node('compressed_probe', context=ros_context)
    raw, jpegs = {}, []
    probe.create_subscription(Image, '/stewart/camera_a/image_raw',
                              lambda m: raw.__setitem__(stamp_to_ns(m.header.stamp), m),
                              SENSOR_QOS)
    spin = Spinner(ros_context, [cam, probe])
    try:
        # Only image_raw subscribed: frames flow, nothing is encoded.
        assert spin.wait_for(lambda: len(raw) >= 10, 15.0), len(raw)
        assert cam.compressed_encoded == 0 and cam.frames >= 10
        sub = probe.create_subscription(CompressedImage, '/stewart/camera_a/image_raw/compressed',
                                        jpegs.append, SENSOR_QOS)
        assert spin.wait_for(lambda: len(jpegs) >= 8, 15.0), len(jpegs)
        assert cam.compressed_encoded >= len(jpegs)
        probe.destroy_subscription(sub)
        assert spin.wait_for(lambda: cam.compressed_pub.get_subscription_count() == 0, 5.0)
        encoded, frames = cam.compressed_encoded, cam.frames
        assert spin.wait_for(lambda: cam.frames >= frames + 8, 10.0)
        assert cam.compressed_encoded == encoded     # unsubscribed: encoding stopped
    finally:
        spin.stop()
    matched = 0
    for msg in jpegs:
        assert msg.format == 'rgb8; jpeg compressed bgr8'
        assert msg.header.frame_id == 'camera_a_optical_frame'
        stamp = stamp_to_ns(msg.header.stamp)
        image = decode(msg.format, msg.data)
        assert image.shape == (H, W, 3)
        if stamp in raw:       # the raw frame of the same stamp (best effort: most arrive)
            matched += 1
            diff = np.abs(image.astype(int) - msg_to_image(raw[stamp]).astype(int))
            assert diff.mean() < 2.0, diff.mean()           # JPEG at quality 80
    assert matched >= len(jpegs) // 2, (matched, len(jpegs))


def test_jpeg_quality_parameter_and_a_devices_own_jpeg_pass_through(ros_context, tmp_path):
    """``compressed.jpeg_quality`` sets the encoder's quality (a lower one: smaller files);
    ``publish(image, stamp, jpeg=...)``, the hook an MJPEG device's backend calls, publishes
    the device's bytes unchanged (no encoding)."""
    sizes = {}
    for quality in (95, 20):
        sub = tmp_path / f'q{quality}'
        sub.mkdir()
        cam = file_camera(ros_context, sub, **{'compressed.jpeg_quality': quality,
                                               'rate_hz': 5.0})
        probe = Node(f'quality_probe_{quality}', context=ros_context)
        got = []
        probe.create_subscription(CompressedImage, '/stewart/camera_a/image_raw/compressed',
                                  got.append, SENSOR_QOS)
        spin = Spinner(ros_context, [cam, probe])
        try:
            assert spin.wait_for(lambda: len(got) >= 2, 15.0)
            if quality == 20:
                device = cv2.imencode('.jpg', np.zeros((H, W, 3), np.uint8))[1].tobytes()
                stamp = ns_to_stamp(123_456_789)
                cam.publish(np.zeros((H, W, 3), np.uint8), stamp, jpeg=device)
                assert spin.wait_for(lambda: any(
                    stamp_to_ns(m.header.stamp) == 123_456_789 for m in got), 5.0)
                passed = next(m for m in got if stamp_to_ns(m.header.stamp) == 123_456_789)
                assert bytes(passed.data) == device
                assert passed.format == 'rgb8; jpeg compressed bgr8'
                assert cam.compressed_passed == 1
        finally:
            spin.stop()
            cam.destroy_node()
            probe.destroy_node()
        sizes[quality] = np.mean([len(m.data) for m in got[:2]])
    assert sizes[20] < 0.7 * sizes[95], sizes
