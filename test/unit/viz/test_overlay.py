"""The view's image overlay (stewart_vision.viz.overlay.overlay_image): the published corners
drawn on the image, scaled down for sending, where the corners are."""

import numpy as np

from stewart_vision.viz.overlay import overlay_image


def test_the_image_overlay_marks_the_published_corners():
    image = np.full((240, 320, 3), 60, np.uint8)
    corners = [(100.0, 80.0), (180.0, 90.0), (170.0, 170.0), (90.0, 160.0)]
    out = overlay_image(image, corners)
    changed = np.any(out != image, axis=2)
    for x, y in corners:
        assert changed[int(y) - 6:int(y) + 7, int(x) - 6:int(x) + 7].any()
    assert not changed[200:, 250:].any()
    missing = overlay_image(image, [])
    assert np.any(missing != image)             # the status text says no marker


def test_the_overlay_scales_wide_images_down_and_marks_the_corners_there():
    image = np.full((480, 640, 3), 60, np.uint8)
    corners = np.array([(200.0, 160.0), (360.0, 180.0), (340.0, 340.0), (180.0, 320.0)])
    out = overlay_image(image, corners, max_width=320)
    assert out.shape == (240, 320, 3)
    changed = np.any(out != 60, axis=2)
    for x, y in (corners + 0.5) / 2 - 0.5:
        assert changed[int(y) - 4:int(y) + 5, int(x) - 4:int(x) + 5].any()
    assert not changed[200:, 250:].any()
    assert overlay_image(image, corners, max_width=0).shape == image.shape
    assert overlay_image(image, corners, max_width=1280).shape == image.shape
