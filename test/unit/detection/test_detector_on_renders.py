"""The marker detector on frames rendered by the project's MuJoCo scene (the issue's accuracy
bar, at 640x480; benchmarks/bench_detector_accuracy.py prints the 1280x960 table).

Truth from the scene's geometry, not from the detector: the markers' corners at the
simulator's plate pose, projected with each camera's model; a square seen by a pinhole camera
is a quadrilateral, so its area and area centroid follow in closed form.
"""

import math

import numpy as np

from stewart_vision.detection.config import DetectorConfig
from stewart_vision.detection.detector import detect_marker
from stewart_vision.geometry.platform import load_platform
from stewart_vision.geometry.polygon import polygon_area_centroid
from stewart_vision.sim.simulation import PlatformSimulation

W, H = 640, 480
N_POSES = 5


def _matched_corner_errors(detected, true):
    """Distances to the true corners in the cyclic order and direction that fit best (the
    detector's own ordering is tested elsewhere)."""
    return min((np.linalg.norm(np.roll(d, -s, axis=0) - true, axis=1)
                for d in (detected, detected[::-1]) for s in range(4)), key=np.sum)


def test_accuracy_on_mujoco_renders_clean_and_with_noise():
    platform = load_platform()
    rng = np.random.default_rng(4)
    noise_rng = np.random.default_rng(5)
    cfg = DetectorConfig()
    err = {'clean': ([], [], []), 'noise': ([], [], [])}
    with PlatformSimulation(platform, W, H) as sim:
        cameras = sim.cameras()
        for pose in platform.envelope.sample(rng, platform.home_pose, N_POSES):
            sim.set_pose(pose)
            true_corners = platform.marker_corners_base(sim.plate_pose())
            for i, name in enumerate(platform.cameras.names):
                truth = cameras[name].project(true_corners[i])
                area, centroid = polygon_area_centroid(truth)
                image = sim.render(name)
                noisy = np.clip(np.rint(image + noise_rng.normal(0.0, 2.0, image.shape)), 0,
                                255).astype(np.uint8)
                for kind, img in (('clean', image), ('noise', noisy)):
                    det = detect_marker(img, cfg)
                    assert det.found, (name, kind, det.message)
                    corners, centroids, areas = err[kind]
                    corners.extend(_matched_corner_errors(det.corners, truth))
                    centroids.append(math.hypot(*(det.centroid - centroid)))
                    areas.append(abs(det.area / area - 1.0))

    def rms(v):
        return math.sqrt(np.mean(np.square(v)))

    corners, centroids, areas = err['clean']
    assert len(corners) == 4 * 3 * N_POSES
    assert rms(corners) <= 0.05, rms(corners)
    assert rms(centroids) <= 0.05, rms(centroids)
    assert max(areas) <= 1e-3, max(areas)
    corners, _, _ = err['noise']
    assert rms(corners) <= 0.1, rms(corners)
