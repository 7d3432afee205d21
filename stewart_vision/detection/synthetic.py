"""Synthetic marker frames with exact (supersampled) area coverage, for tests and benchmarks.

Independent of the detector: shapes are described in continuous pixel coordinates (OpenCV
convention, pixel (u, v) covers [u - 0.5, u + 0.5] x [v - 0.5, v + 0.5]) and every pixel gets
the fraction of its area inside the shape.  Pixels that are provably fully inside or outside get
0 or 1 exactly; the others are supersampled on an ``ss x ss`` grid (default 16, i.e. 1/256
coverage steps whose errors average out along slanted edges).  An optional ``lens`` (with
``undistort_pixels``) renders shapes that are straight-edged in undistorted pixels.
"""

from __future__ import annotations

import math
from typing import Iterable, Optional, Sequence, Tuple

import numpy as np

from stewart_vision.geometry.polygon import polygon_area_centroid  # noqa: F401 (used by the tests)

# The shipped marker (linear 0.05, 0.4, 0.1) and plate (0.8 grey) as the simulated cameras see
# them under the scene's light.
MARKER_RGB = (14, 111, 28)
PLATE_RGB = (222, 222, 222)


class Polygon:
    """Convex polygon (N, 2) in pixel coordinates, any orientation."""

    def __init__(self, vertices):
        v = np.asarray(vertices, dtype=np.float64)
        area2 = np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
        if area2 < 0:
            v = v[::-1]
        self.vertices = v
        e = np.roll(v, -1, axis=0) - v
        n = np.stack((-e[:, 1], e[:, 0]), axis=1)          # inward normals (ccw in y-down)
        n /= np.hypot(n[:, 0], n[:, 1])[:, None]
        # For an area2 > 0 polygon in (x, y) the interior is to the left of each edge.
        self._n = n
        self._c = (n * v).sum(axis=1)

    def bbox(self):
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def signed_distance(self, pts):
        """Positive inside; min over edges of the distance to each edge line."""
        return (pts @ self._n.T - self._c).min(axis=1)


class Disc:
    def __init__(self, centre, radius):
        self.centre = np.asarray(centre, dtype=np.float64)
        self.radius = float(radius)

    def bbox(self):
        return self.centre - self.radius, self.centre + self.radius

    def signed_distance(self, pts):
        return self.radius - np.hypot(pts[:, 0] - self.centre[0], pts[:, 1] - self.centre[1])


def coverage(shape_hw: Tuple[int, int], shape, ss: int = 16, lens=None) -> np.ndarray:
    """Area coverage (H, W) float64 of ``shape`` (Polygon or Disc)."""
    H, W = shape_hw
    cov = np.zeros((H, W), dtype=np.float64)
    lo, hi = shape.bbox()
    pad = 2
    if lens is not None:
        # bounding box in raw pixels: sample the shape's bbox outline densely and distort it
        xs = np.linspace(lo[0], hi[0], 64)
        ys = np.linspace(lo[1], hi[1], 64)
        outline = np.concatenate([np.stack((xs, np.full_like(xs, lo[1])), 1),
                                  np.stack((xs, np.full_like(xs, hi[1])), 1),
                                  np.stack((np.full_like(ys, lo[0]), ys), 1),
                                  np.stack((np.full_like(ys, hi[0]), ys), 1)])
        raw = np.asarray(lens.distort_pixels(outline))
        lo, hi = raw.min(axis=0), raw.max(axis=0)
        pad = 4
    x0 = max(int(math.floor(lo[0])) - pad, 0)
    y0 = max(int(math.floor(lo[1])) - pad, 0)
    x1 = min(int(math.ceil(hi[0])) + pad + 1, W)
    y1 = min(int(math.ceil(hi[1])) + pad + 1, H)
    if x1 <= x0 or y1 <= y0:
        return cov
    yy, xx = np.mgrid[y0:y1, x0:x1]
    centres = np.stack((xx.ravel(), yy.ravel()), axis=1).astype(np.float64)
    margin = 0.7072
    if lens is not None:
        centres = np.asarray(lens.undistort_pixels(centres), dtype=np.float64)
        margin = 1.2
    d = shape.signed_distance(centres)
    block = np.zeros(d.size)
    block[d >= margin] = 1.0
    edge = np.flatnonzero(np.abs(d) < margin)
    if edge.size:
        off = (np.arange(ss) + 0.5) / ss - 0.5
        ox, oy = np.meshgrid(off, off)
        sub = np.stack((ox.ravel(), oy.ravel()), axis=1)
        ex = xx.ravel()[edge].astype(np.float64)
        ey = yy.ravel()[edge].astype(np.float64)
        chunk = max(1, 400000 // sub.shape[0])
        for i in range(0, edge.size, chunk):
            sl = slice(i, i + chunk)
            p = np.stack((ex[sl][:, None] + sub[None, :, 0],
                          ey[sl][:, None] + sub[None, :, 1]), axis=2).reshape(-1, 2)
            if lens is not None:
                p = np.asarray(lens.undistort_pixels(p), dtype=np.float64)
            inside = shape.signed_distance(p) > 0
            block[edge[sl]] = inside.reshape(-1, sub.shape[0]).mean(axis=1)
    cov[y0:y1, x0:x1] = block.reshape(y1 - y0, x1 - x0)
    return cov


def render(width: int, height: int, layers: Iterable, background=PLATE_RGB,
           gain: Optional[np.ndarray] = None, noise_sigma: float = 0.0, rng=None,
           ss: int = 16, lens=None) -> np.ndarray:
    """RGB uint8 frame: ``layers`` is a sequence of (shape, rgb) painted in order.

    ``gain``: optional (H, W) multiplicative illumination field; ``noise_sigma``: Gaussian noise
    in grey levels added before rounding.
    """
    img = np.empty((height, width, 3), dtype=np.float64)
    img[:] = np.asarray(background, dtype=np.float64)
    for shape, rgb in layers:
        c = coverage((height, width), shape, ss=ss, lens=lens)[..., None]
        img = img * (1.0 - c) + np.asarray(rgb, dtype=np.float64) * c
    if gain is not None:
        img *= np.asarray(gain, dtype=np.float64)[..., None]
    if noise_sigma > 0:
        rng = np.random.default_rng() if rng is None else rng
        img += rng.normal(0.0, noise_sigma, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def gain_ramp(width: int, height: int, g0: float = 0.6, g1: float = 1.2,
              angle_deg: float = 30.0) -> np.ndarray:
    """Linear illumination gain from ``g0`` to ``g1`` across the image along ``angle_deg``."""
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float64)
    a = math.radians(angle_deg)
    p = xx * math.cos(a) + yy * math.sin(a)
    p = (p - p.min()) / max(p.max() - p.min(), 1e-9)
    return g0 + (g1 - g0) * p


def random_square(rng, width: int, height: int, side_px: Sequence[float] = (150, 170),
                  angle_deg: Sequence[float] = (7, 23), perspective: float = 0.03,
                  border: float = 20.0, centre=None) -> np.ndarray:
    """Corners (4, 2) of a square of random side/rotation/position with slight perspective.

    The rotation magnitude is drawn from ``angle_deg`` with a random sign and a random multiple
    of 90 deg; ``perspective`` is the relative scale change across the square (a keystone).
    """
    side = rng.uniform(*side_px)
    ang = math.radians(rng.uniform(*angle_deg)) * rng.choice((-1, 1)) \
        + rng.integers(0, 4) * 0.5 * math.pi
    half = 0.5 * side
    sq = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    # keystone: scale each corner by 1 + p * (projection on a random direction)
    phi = rng.uniform(0, 2 * math.pi)
    dirn = np.array([math.cos(phi), math.sin(phi)])
    k = 1.0 + perspective * rng.uniform(-1, 1) * (sq @ dirn) / half
    sq = sq * k[:, None]
    rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
    sq = sq @ rot.T
    ext = np.abs(sq).max(axis=0)
    if centre is None:
        lo = ext + border
        hi = np.array([width, height]) - ext - border
        centre = rng.uniform(lo, hi)
    return sq + np.asarray(centre, dtype=np.float64)


def render_marker(width: int, height: int, corners, colour=MARKER_RGB, background=PLATE_RGB,
                  extra_layers=(), **kw) -> np.ndarray:
    return render(width, height, [(Polygon(corners), colour)] + list(extra_layers),
                  background=background, **kw)


class RadialLens:
    """Simple radial distortion about ``centre``: raw = c + (p - c)(1 + k1 r^2), r in units of
    ``norm`` pixels.  Undistortion by fixed-point iteration (converges for small k1)."""

    def __init__(self, centre, k1: float, norm: float):
        self.c = np.asarray(centre, dtype=np.float64)
        self.k1 = float(k1)
        self.norm = float(norm)

    def distort_pixels(self, pts):
        d = (np.asarray(pts, dtype=np.float64) - self.c) / self.norm
        r2 = (d * d).sum(axis=1, keepdims=True)
        return self.c + d * (1.0 + self.k1 * r2) * self.norm

    def undistort_pixels(self, pts):
        q = (np.asarray(pts, dtype=np.float64) - self.c) / self.norm
        d = q.copy()
        for _ in range(30):
            r2 = (d * d).sum(axis=1, keepdims=True)
            d = q / (1.0 + self.k1 * r2)
        return self.c + d * self.norm


def render_aruco_frame(width: int, height: int, side_px: float, angle_deg: float,
                       centre=None, dict_id=None, marker_id: int = 0) -> np.ndarray:
    """RGB frame with an ArUco marker whose black square is ``side_px`` on a side (grey plate,
    one-cell white quiet zone), rotated by ``angle_deg``; for speed comparisons."""
    import cv2
    dict_id = cv2.aruco.DICT_4X4_50 if dict_id is None else dict_id
    dictionary = cv2.aruco.getPredefinedDictionary(dict_id)
    cells = 6                       # 4x4 bits + 1-cell black border
    cell = 40
    mk = cv2.aruco.generateImageMarker(dictionary, marker_id, cells * cell)
    tile = np.full(((cells + 2) * cell,) * 2, 255, np.uint8)
    tile[cell:-cell, cell:-cell] = mk
    if centre is None:
        centre = (width / 2.0, height / 2.0)
    scale = side_px / (cells * cell)
    m = cv2.getRotationMatrix2D((tile.shape[1] / 2.0, tile.shape[0] / 2.0), angle_deg, scale)
    m[:, 2] += np.asarray(centre) - np.array([tile.shape[1] / 2.0, tile.shape[0] / 2.0])
    grey = cv2.warpAffine(tile, m, (width, height), flags=cv2.INTER_AREA,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=PLATE_RGB[0])
    return np.repeat(grey[..., None], 3, axis=2)
