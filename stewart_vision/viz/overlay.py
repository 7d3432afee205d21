"""The detector's debug overlay: an image with a marker detection drawn on it (the coarse
hits, the region, the edge points, the corners and centroid, the status), and the view's
overlay of a published marker's corners alone on an image scaled down for sending."""

from __future__ import annotations

import cv2
import numpy as np

from stewart_vision.detection.config import DetectionStatus, MarkerDetection, check_image
from stewart_vision.geometry.polygon import polygon_area_centroid

__all__ = ['draw_overlay', 'overlay_image']

_STATUS_COLOURS = {
    DetectionStatus.FOUND: (0, 255, 0),
    DetectionStatus.NOT_FOUND: (255, 0, 0),
    DetectionStatus.CUT_BY_BORDER: (255, 160, 0),
    DetectionStatus.NOT_SQUARE: (255, 0, 255),
}


def draw_overlay(image: np.ndarray, detection: MarkerDetection) -> np.ndarray:
    """Return an RGB copy of ``image`` with the detection drawn on it (debug view)."""
    check_image(image)
    out = np.ascontiguousarray(image).copy()
    H, W = out.shape[:2]
    lw = max(1, round(max(H, W) / 640))
    sh = 4
    f = float(1 << sh)

    def pt(p):
        return (int(round(p[0] * f)), int(round(p[1] * f)))

    for x, y in np.asarray(detection.coarse_hits).reshape(-1, 2):
        cv2.circle(out, pt((x, y)), int(2 * lw * f), (255, 255, 0), -1, cv2.LINE_AA, sh)
    if detection.roi is not None:
        x0, y0, x1, y1 = detection.roi
        cv2.rectangle(out, (x0, y0), (x1 - 1, y1 - 1), (0, 200, 255), lw)
    for pts in detection.edge_points:
        for p in np.asarray(pts).reshape(-1, 2)[::2]:
            cv2.circle(out, pt(p), int(lw * f), (255, 0, 0), -1, cv2.LINE_AA, sh)
    colour = _STATUS_COLOURS.get(detection.status, (255, 255, 255))
    if detection.corners is not None:
        c = detection.corners
        for k in range(4):
            a, b = c[k], c[(k + 1) % 4]
            d = b - a
            cv2.line(out, pt(a - 0.1 * d), pt(b + 0.1 * d), colour, lw, cv2.LINE_AA, sh)
        for k, p in enumerate(c):
            cv2.circle(out, pt(p), int(4 * lw * f), (255, 255, 255), lw, cv2.LINE_AA, sh)
            cv2.putText(out, str(k), (int(p[0]) + 6 * lw, int(p[1]) - 6 * lw),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.4 * lw, (255, 255, 255), lw, cv2.LINE_AA)
    if detection.centroid is not None:
        cx, cy = detection.centroid
        r = 6 * lw
        cv2.line(out, pt((cx - r, cy)), pt((cx + r, cy)), (255, 255, 255), lw, cv2.LINE_AA, sh)
        cv2.line(out, pt((cx, cy - r)), pt((cx, cy + r)), (255, 255, 255), lw, cv2.LINE_AA, sh)
    text = detection.status.value
    if detection.found:
        text += f'  area {detection.area:.1f} px^2'
    elif detection.message:
        text += ': ' + detection.message
    cv2.putText(out, text[:90], (5, 15 * lw), cv2.FONT_HERSHEY_SIMPLEX, 0.45 * lw, colour, lw,
                cv2.LINE_AA)
    return out


def overlay_image(image: np.ndarray, corners, max_width: int = 0) -> np.ndarray:
    """:func:`draw_overlay` of the published ``corners`` (4, 2) px alone (None: no marker
    message for this frame; an empty sequence: the marker was not found), on ``image``
    scaled down to ``max_width`` pixels where it is wider (0: full size); the area it prints
    is the full-size image's."""
    image = np.ascontiguousarray(image)
    scale = 1.0
    if max_width and image.ndim >= 2 and image.shape[1] > max_width:
        scale = max_width / image.shape[1]
        size = (int(max_width), max(1, round(image.shape[0] * scale)))
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    if corners is None or len(corners) != 4:
        det = MarkerDetection(DetectionStatus.NOT_FOUND, None, None, float('nan'), None,
                              np.zeros((0, 2)), (), 'no marker in this frame'
                              if corners is not None else 'no marker message for this frame')
    else:
        area, centroid = polygon_area_centroid(corners)
        # to the scaled image's pixels (pixel centres at integers)
        c, centroid = ((np.asarray(v, dtype=float) + 0.5) * scale - 0.5
                       for v in (corners, centroid))
        det = MarkerDetection(DetectionStatus.FOUND, c, centroid, abs(float(area)),
                              None, np.zeros((0, 2)), (), '')
    return draw_overlay(image, det)
