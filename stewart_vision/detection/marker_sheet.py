"""A printable, true-scale sheet of the platform's three square markers.

The sheet (A4 or US letter) holds the markers A, B, C (side ``marker.side_m`` from the platform
description, in its configured colour), crop marks on the extensions of every edge (cut along
them: the cut is the square's edge), a 100 mm scale bar with 10 mm ticks to check the printer's
scale with a ruler, and a line of text saying what was printed.

* PNG: ``side_mm / 25.4 * dpi`` pixels per square (40 mm at 300 dpi: 472 px), with the
  resolution in the PNG's pHYs chunk (pixels per metre) and the sizes in a tEXt chunk, so that
  printing "at 100 %" / "actual size" gives the true size.
* PDF: vector drawing in points (1/72 in), exact at any printer resolution.

Colour: the platform's ``marker.rgb`` is a linear colour; the sheet holds its sRGB encoding
(what a printer driver expects), or the raw values with ``linear_to_srgb=False``.
"""

from __future__ import annotations

from dataclasses import dataclass
import struct
import zlib

import numpy as np

PAGE_SIZES_MM = {'a4': (210.0, 297.0), 'letter': (215.9, 279.4)}
MM_PER_INCH = 25.4
SCALE_BAR_MM = 100.0
CROP_GAP_MM = 2.0
CROP_LENGTH_MM = 6.0


def linear_to_srgb(rgb) -> np.ndarray:
    """sRGB encoding (0..1) of linear RGB values (0..1)."""
    c = np.clip(np.asarray(rgb, dtype=float), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


@dataclass(frozen=True)
class SheetLayout:
    """Where things go on the page, in mm from the top-left corner of the page (y down)."""

    page_mm: tuple[float, float]
    side_mm: float
    squares_mm: tuple[tuple[float, float], ...]   # top-left corner of each square
    labels: tuple[str, ...]
    scale_bar_mm: tuple[float, float]             # left end of the scale bar
    text_mm: tuple[float, float]

    @property
    def crop_marks_mm(self) -> list[tuple[float, float, float, float]]:
        """Line segments (x0, y0, x1, y1): two per corner, along the edges' extensions."""
        out = []
        g, n = CROP_GAP_MM, CROP_LENGTH_MM
        for x, y in self.squares_mm:
            s = self.side_mm
            for cx, sx in ((x, -1), (x + s, 1)):
                for cy, sy in ((y, -1), (y + s, 1)):
                    out.append((cx + sx * g, cy, cx + sx * (g + n), cy))     # along x
                    out.append((cx, cy + sy * g, cx, cy + sy * (g + n)))     # along y
        return out


def sheet_layout(side_mm: float, page: str = 'a4', labels=('A', 'B', 'C')) -> SheetLayout:
    """Markers in rows across the page, crop marks around them, the scale bar below."""
    if page not in PAGE_SIZES_MM:
        raise ValueError(f'page must be one of {sorted(PAGE_SIZES_MM)}, got {page!r}')
    if not 1.0 <= side_mm <= 150.0:
        raise ValueError(f'marker side {side_mm} mm is outside 1..150 mm')
    w, h = PAGE_SIZES_MM[page]
    margin = 10.0
    pitch = side_mm + 2 * (CROP_GAP_MM + CROP_LENGTH_MM) + 4.0
    per_row = max(1, int((w - 2 * margin) // pitch))
    squares = []
    top = margin + 20.0
    for i in range(len(labels)):
        row, col = divmod(i, per_row)
        n_row = min(per_row, len(labels) - row * per_row)
        x0 = (w - n_row * pitch) / 2 + col * pitch + (pitch - side_mm) / 2
        squares.append((x0, top + row * (pitch + 8.0)))
    bottom = squares[-1][1] + side_mm + CROP_GAP_MM + CROP_LENGTH_MM + 20.0
    if bottom + 30.0 > h:
        raise ValueError(f'{len(labels)} markers of {side_mm} mm do not fit on {page}')
    return SheetLayout((w, h), side_mm, tuple(squares), tuple(labels),
                       ((w - SCALE_BAR_MM) / 2, bottom), (margin, margin + 5.0))


def _describe(side_mm: float, dpi: float | None) -> str:
    s = f'stewart_vision markers A B C: squares {side_mm:g} mm. Print at 100 % (actual size)'
    return s + (f', {dpi:g} dpi.' if dpi else '.') + ' Check: the bar is 100 mm.'


# --- PNG -----------------------------------------------------------------------------------------
def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack('>I', len(data)) + kind + data + \
        struct.pack('>I', zlib.crc32(kind + data) & 0xFFFFFFFF)


def png_with_metadata(png: bytes, dpi: float, text: dict[str, str]) -> bytes:
    """Insert pHYs (pixels per metre) and tEXt chunks right after the IHDR chunk."""
    if png[:8] != b'\x89PNG\r\n\x1a\n':
        raise ValueError('not a PNG')
    ihdr_end = 8 + 4 + 4 + 13 + 4
    ppm = int(round(dpi / MM_PER_INCH * 1000.0))
    extra = _png_chunk(b'pHYs', struct.pack('>IIB', ppm, ppm, 1))
    for key, value in text.items():
        extra += _png_chunk(b'tEXt', key.encode('latin-1') + b'\0' +
                            value.encode('latin-1', 'replace'))
    return png[:ihdr_end] + extra + png[ihdr_end:]


def png_dpi(png: bytes) -> float | None:
    """The resolution (dots per inch) in a PNG's pHYs chunk, or None."""
    pos = 8
    while pos + 8 <= len(png):
        length, kind = struct.unpack('>I4s', png[pos:pos + 8])
        if kind == b'pHYs':
            ppx, _, unit = struct.unpack('>IIB', png[pos + 8:pos + 17])
            return ppx * MM_PER_INCH / 1000.0 if unit == 1 else None
        pos += 12 + length
    return None


def render_sheet(layout: SheetLayout, dpi: float, rgb: np.ndarray) -> np.ndarray:
    """The sheet as an RGB uint8 image at dpi; squares are exactly round(side/25.4*dpi) px."""
    import cv2
    px = dpi / MM_PER_INCH

    def p(v):
        return int(round(v * px))

    w, h = p(layout.page_mm[0]), p(layout.page_mm[1])
    img = np.full((h, w, 3), 255, np.uint8)
    colour = tuple(int(round(255 * c)) for c in rgb)
    side = p(layout.side_mm)
    thick = max(1, p(0.2))
    font_scale = px * 0.12
    for (x, y), label in zip(layout.squares_mm, layout.labels):
        img[p(y):p(y) + side, p(x):p(x) + side] = colour
        cv2.putText(img, label, (p(x + layout.side_mm / 2 - 2.5),
                                 p(y + layout.side_mm + CROP_GAP_MM + CROP_LENGTH_MM + 7)),
                    cv2.FONT_HERSHEY_SIMPLEX, font_scale * 1.5, (0, 0, 0), max(1, p(0.4)),
                    cv2.LINE_AA)
    for x0, y0, x1, y1 in layout.crop_marks_mm:
        cv2.line(img, (p(x0), p(y0)), (p(x1), p(y1)), (0, 0, 0), thick)
    bx, by = layout.scale_bar_mm
    img[p(by) - thick:p(by) + thick, p(bx):p(bx + SCALE_BAR_MM) + 1] = 0
    for i in range(11):
        tick = 4.0 if i % 5 == 0 else 2.0
        cv2.line(img, (p(bx + 10 * i), p(by - tick)), (p(bx + 10 * i), p(by)), (0, 0, 0),
                 thick)
    cv2.putText(img, '100 mm', (p(bx + SCALE_BAR_MM / 2 - 7), p(by + 7)),
                cv2.FONT_HERSHEY_SIMPLEX, font_scale, (0, 0, 0), max(1, p(0.25)), cv2.LINE_AA)
    cv2.putText(img, _describe(layout.side_mm, dpi), (p(layout.text_mm[0]),
                                                      p(layout.text_mm[1])),
                cv2.FONT_HERSHEY_SIMPLEX, font_scale * 0.8, (0, 0, 0), max(1, p(0.2)),
                cv2.LINE_AA)
    return img


def write_png(path: str, layout: SheetLayout, dpi: float, rgb: np.ndarray) -> np.ndarray:
    """Write the sheet PNG (with pHYs and tEXt metadata); returns the RGB image."""
    import cv2
    img = render_sheet(layout, dpi, rgb)
    ok, data = cv2.imencode('.png', img[..., ::-1])
    if not ok:
        raise ValueError('PNG encoding failed')
    meta = {'Title': 'stewart_vision markers',
            'Description': _describe(layout.side_mm, dpi),
            'MarkerSide': f'{layout.side_mm:g} mm',
            'Resolution': f'{dpi:g} dpi',
            'PageSize': f'{layout.page_mm[0]:g} x {layout.page_mm[1]:g} mm'}
    with open(path, 'wb') as f:
        f.write(png_with_metadata(data.tobytes(), dpi, meta))
    return img


# --- PDF -----------------------------------------------------------------------------------------
def pdf_bytes(layout: SheetLayout, rgb: np.ndarray) -> bytes:
    """A one-page vector PDF of the sheet (sizes exact; 1 pt = 25.4 / 72 mm)."""
    k = 72.0 / MM_PER_INCH
    page_w, page_h = layout.page_mm[0] * k, layout.page_mm[1] * k

    def xy(x, y):       # mm from top-left, y down -> points from bottom-left, y up
        return x * k, page_h - y * k

    ops = []
    r, g, b = (float(c) for c in rgb)
    s = layout.side_mm * k
    for (x, y), label in zip(layout.squares_mm, layout.labels):
        px, py = xy(x, y + layout.side_mm)
        ops.append(f'{r:.4f} {g:.4f} {b:.4f} rg {px:.4f} {py:.4f} {s:.4f} {s:.4f} re f')
        lx, ly = xy(x + layout.side_mm / 2 - 2.0,
                    y + layout.side_mm + CROP_GAP_MM + CROP_LENGTH_MM + 6)
        ops.append(f'0 g BT /F1 14 Tf {lx:.3f} {ly:.3f} Td ({label}) Tj ET')
    ops.append(f'0 G {0.2 * k:.4f} w')
    for x0, y0, x1, y1 in layout.crop_marks_mm:
        a, c = xy(x0, y0), xy(x1, y1)
        ops.append(f'{a[0]:.4f} {a[1]:.4f} m {c[0]:.4f} {c[1]:.4f} l S')
    bx, by = layout.scale_bar_mm
    a, c = xy(bx, by), xy(bx + SCALE_BAR_MM, by)
    ops.append(f'{0.4 * k:.4f} w {a[0]:.4f} {a[1]:.4f} m {c[0]:.4f} {c[1]:.4f} l S '
               f'{0.2 * k:.4f} w')
    for i in range(11):
        tick = 4.0 if i % 5 == 0 else 2.0
        a, c = xy(bx + 10 * i, by - tick), xy(bx + 10 * i, by)
        ops.append(f'{a[0]:.4f} {a[1]:.4f} m {c[0]:.4f} {c[1]:.4f} l S')
    tx, ty = xy(bx + SCALE_BAR_MM / 2 - 7, by + 6)
    ops.append(f'0 g BT /F1 9 Tf {tx:.3f} {ty:.3f} Td (100 mm) Tj ET')
    tx, ty = xy(*layout.text_mm)
    ops.append(f'0 g BT /F1 8 Tf {tx:.3f} {ty:.3f} Td ({_describe(layout.side_mm, None)}) '
               'Tj ET')
    content = '\n'.join(ops).encode('latin-1')
    objects = [
        b'<< /Type /Catalog /Pages 2 0 R >>',
        b'<< /Type /Pages /Kids [3 0 R] /Count 1 >>',
        (f'<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {page_w:.4f} {page_h:.4f}] '
         '/Resources << /Font << /F1 5 0 R >> >> /Contents 4 0 R >>').encode(),
        b'<< /Length ' + str(len(content)).encode() + b' >>\nstream\n' + content +
        b'\nendstream',
        b'<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica >>',
    ]
    out = bytearray(b'%PDF-1.4\n')
    offsets = []
    for i, body in enumerate(objects, start=1):
        offsets.append(len(out))
        out += f'{i} 0 obj\n'.encode() + body + b'\nendobj\n'
    xref = len(out)
    out += f'xref\n0 {len(objects) + 1}\n0000000000 65535 f \n'.encode()
    for off in offsets:
        out += f'{off:010d} 00000 n \n'.encode()
    out += (f'trailer\n<< /Size {len(objects) + 1} /Root 1 0 R >>\nstartxref\n{xref}\n'
            '%%EOF\n').encode()
    return bytes(out)


def write_pdf(path: str, layout: SheetLayout, rgb: np.ndarray) -> None:
    with open(path, 'wb') as f:
        f.write(pdf_bytes(layout, rgb))


def default_png_name(side_mm: float, dpi: float) -> str:
    """File name that carries the physical size: stewart_markers_40mm_300dpi.png."""
    return f'stewart_markers_{side_mm:g}mm_{dpi:g}dpi.png'


def marker_sheet(platform, png_path: str, dpi: float = 300.0, pdf_path: str | None = None,
                 page: str = 'a4', srgb: bool = True) -> np.ndarray:
    """Write the platform's marker sheet; returns the RGB image of the PNG."""
    if not 72 <= dpi <= 2400:
        raise ValueError(f'dpi must be in 72..2400, got {dpi:g}')
    side_mm = platform.marker_side_m * 1000.0
    layout = sheet_layout(side_mm, page)
    rgb = linear_to_srgb(platform.marker_rgb) if srgb else np.asarray(platform.marker_rgb)
    img = write_png(png_path, layout, dpi, rgb)
    if pdf_path:
        write_pdf(pdf_path, layout, rgb)
    return img
