"""The printable marker sheet is true to scale: measured squares, DPI metadata, PDF, CLI."""

import re

import cv2
import numpy as np

from stewart_vision.detection.marker_sheet import (linear_to_srgb, marker_sheet, pdf_bytes,
                                                   png_dpi, sheet_layout)
from stewart_vision.geometry.platform import load_platform
from stewart_vision.tools import print_markers


def _squares(image_bgr, rgb):
    """Bounding boxes (x, y, w, h) of the marker-coloured regions of a written sheet."""
    colour = np.array([int(round(255 * c)) for c in rgb[::-1]])
    mask = np.all(np.abs(image_bgr.astype(int) - colour) <= 1, axis=2).astype(np.uint8)
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask)
    return [tuple(s[:4]) for s in stats[1:] if s[4] > 100]


def test_40mm_at_300dpi_is_472px(tmp_path):
    platform = load_platform()
    assert abs(platform.marker_side_m - 0.04) < 1e-12
    path = tmp_path / 'sheet.png'
    marker_sheet(platform, str(path), 300)
    image = cv2.imread(str(path))
    assert image.shape[:2] == (round(297 / 25.4 * 300), round(210 / 25.4 * 300))
    squares = _squares(image, linear_to_srgb(platform.marker_rgb))
    assert len(squares) == 3
    for x, y, w, h in squares:
        assert w == 472 and h == 472
    data = path.read_bytes()
    assert abs(png_dpi(data) - 300) < 0.01
    assert b'MarkerSide\x0040 mm' in data


def test_other_dpi_scales(tmp_path):
    platform = load_platform()
    marker_sheet(platform, str(tmp_path / 's.png'), 150)
    squares = _squares(cv2.imread(str(tmp_path / 's.png')), linear_to_srgb(platform.marker_rgb))
    assert all(w == round(40 / 25.4 * 150) for _, _, w, _ in squares)


def test_pdf_is_vector_and_true_scale():
    layout = sheet_layout(40.0, 'a4')
    pdf = pdf_bytes(layout, np.array([0.2, 0.7, 0.3]))
    assert pdf.startswith(b'%PDF-1.4') and pdf.rstrip().endswith(b'%%EOF')
    assert b'/MediaBox [0 0 595.2756 841.8898]' in pdf
    side_pt = 40.0 / 25.4 * 72
    rects = re.findall(rb'([\d.]+) ([\d.]+) re f', pdf)
    assert len(rects) == 3 and all(abs(float(w) - side_pt) < 1e-3 for w, _ in rects)


def test_cli_writes_named_png_and_pdf(tmp_path, capsys):
    code = print_markers.main(['-o', str(tmp_path), '--pdf', str(tmp_path / 'm.pdf')])
    assert code == 0
    assert (tmp_path / 'stewart_markers_40mm_300dpi.png').exists()
    assert (tmp_path / 'm.pdf').read_bytes().startswith(b'%PDF')
    assert '472 px' in capsys.readouterr().out


def test_cli_bad_output_folder_is_exit_2(tmp_path, capsys):
    code = print_markers.main(['-o', str(tmp_path / 'no' / 'x.png')])
    err = capsys.readouterr().err
    assert code == 2 and err.count('\n') == 1
