"""calibrate_intrinsics grabs its frames from a ROS 2 image topic (loopback, this run's
domain)."""

import threading
import time

import numpy as np
import rclpy
from rclpy.context import Context
from sensor_msgs.msg import Image
from std_msgs.msg import Header

from stewart_vision.ros.conversions import image_to_msg
from stewart_vision.tools.calibrate_intrinsics import frames_from_topic


def test_frames_are_grabbed_from_an_image_topic():
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('board_player', context=ctx)
    pub = node.create_publisher(Image, '/calibration_test/image_raw', 5)
    frame = np.zeros((48, 64, 3), np.uint8)
    frame[..., 0] = 200                         # red, RGB
    stop = threading.Event()

    def publish():
        while not stop.is_set():
            pub.publish(image_to_msg(frame, Header(frame_id='camera')))
            time.sleep(0.05)
    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    try:
        frames = frames_from_topic('/calibration_test/image_raw', 3, period_s=0.1,
                                   timeout_s=30.0)
    finally:
        stop.set()
        thread.join()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert len(frames) == 3
    name, rgb = frames[0]
    assert rgb.shape == (48, 64, 3) and tuple(rgb[0, 0]) == (200, 0, 0)
