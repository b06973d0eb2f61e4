"""Circular coded targets of seed 000 (section 2.1.1) [CodingImages2020]: design and printing.

Five concentric layers around the centre, in units of the template radius R (the seed leaves
the proportions open; ours are chosen for detection at small size and centre accuracy):

======  ==============  =========================================================
layer   radii           content
======  ==============  =========================================================
1       0 - 0.25 R      black 3/4 disc; the missing quarter is [-90 deg, 0) in the
                        target's frame (x right, y up as printed)
2       0.25 - 0.50 R   white ring
3       0.50 - 0.75 R   black ring (its two edges give the concentric ellipse pair)
4       0.75 - 1.00 R   white ring
5       1.00 - 2.00 R   coding ring: 24 sectors of 15 deg, black = 0, white = 1
======  ==============  =========================================================

Why these proportions: the four template bands have equal width R/4, which maximizes the
narrowest band. A target 30 px across (R = 7.5 px) keeps 1.9 px bands, which survive a blur of
sigma 1 px (a 1.9 px white band between black keeps ~66 % of its contrast). The black ring's
inner and outer edges are two concentric circles: their images give the projected centre
exactly (no eccentricity bias), which a single ellipse's centre does not.

Reading (seed 000 2.1.2): scanning the 3/4 disc counter-clockwise, the *baseline* is where
the missing (white) quarter turns black, i.e. the +x axis of the target frame. Sector k spans
[15 k, 15 (k + 1)) degrees counter-clockwise from the baseline, and sector 0 is the most
significant bit of the id.

The printed size of a coded target is its outer (coding ring) diameter D = 4 R; in a site map
the marker's ``size`` is D.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from indoorpose._io import OutputFile, atomic_write_bytes, atomic_write_text
from indoorpose.markers.coded_codes import N_SECTORS, bits_from_id

__all__ = [
    "CODED_FAMILY", "DISC_R", "WHITE1_R", "BLACK_R", "TEMPLATE_R", "CODE_R", "PRINT_MARGIN", "MAX_TARGET_PX",
    "MIN_TARGET_PX", "check_target_size",
    "target_value", "render_target", "target_image", "write_png", "write_svg", "write_sheet_pdf",
]

CODED_FAMILY = "coded24"
# radii in units of the template radius R
DISC_R = 0.25
WHITE1_R = 0.50
BLACK_R = 0.75
TEMPLATE_R = 1.0
CODE_R = 2.0
# white margin of a printed target on each side, in units of the outer diameter D
PRINT_MARGIN = 0.2
#: largest target image side, pixels (a 0.3 m target at 600 dpi is 9921 px; drawing costs ~50 bytes a pixel)
MAX_TARGET_PX = 10_000
#: smallest outer diameter that still draws 24 sectors, pixels
MIN_TARGET_PX = 24


def target_value(x: NDArray[np.float64], y: NDArray[np.float64], code_id: int) -> NDArray[np.float64]:
    """Reflectance (0 black, 1 white) of the target at plane points.

    Parameters
    ----------
    x, y : ndarray, same shape
        Target-frame coordinates in units of R (x right, y up as printed, origin at the centre).
    code_id : int
        24-bit id.

    Returns
    -------
    ndarray, same shape: 0.0 or 1.0 (white outside the coding ring).
    """
    bits = bits_from_id(code_id).astype(float)
    r = np.hypot(x, y)
    ang = np.mod(np.arctan2(y, x), 2 * np.pi)
    out = np.ones(np.broadcast(x, y).shape)
    code = (r >= TEMPLATE_R) & (r < CODE_R)
    sector = np.minimum((ang / (2 * np.pi / N_SECTORS)).astype(int), N_SECTORS - 1)
    out[code] = bits[sector[code]]
    out[(r >= WHITE1_R) & (r < BLACK_R)] = 0.0
    # the 3/4 disc: black except the quarter [-90 deg, 0) = [270, 360) deg
    disc = (r < DISC_R) & (ang < 1.5 * np.pi)
    out[disc] = 0.0
    return out


def render_target(code_id: int, side_px: int, diameter_px: float, supersample: int = 4,
                  center: tuple[float, float] | None = None) -> NDArray[np.float32]:
    """Anti-aliased raster of a target, values in [0, 1].

    Parameters
    ----------
    code_id : int
    side_px : int
        Width and height of the square image.
    diameter_px : float
        Outer (coding ring) diameter in pixels.
    supersample : int
        Samples per pixel side.
    center : (float, float), optional
        Target centre in OpenCV pixel coordinates; default the image centre ((w-1)/2, (h-1)/2).

    Returns
    -------
    ndarray, shape (side_px, side_px), float32
    """
    cu, cv = ((side_px - 1) / 2.0, (side_px - 1) / 2.0) if center is None else center
    R = diameter_px / 4.0
    offs = (np.arange(supersample) + 0.5) / supersample - 0.5
    acc = np.zeros((side_px, side_px), np.float64)
    u = np.arange(side_px, dtype=np.float64)
    for dv in offs:
        for du in offs:
            x = (u[None, :] + du - cu) / R
            y = -(u[:, None] + dv - cv) / R
            acc += target_value(x, y, code_id)
    return (acc / supersample**2).astype(np.float32)


def target_image(code_id: int, diameter_px: float, label: bool = True) -> NDArray[np.uint8]:
    """A printable grayscale target: white square, target centred, id printed outside the ring.

    Parameters
    ----------
    code_id : int
    diameter_px : float
        Outer diameter in pixels (``M * N`` for M metres at N pixels per metre).
    label : bool
        Print the id small in the bottom-left corner, outside the coding ring.

    Returns
    -------
    ndarray (S, S) uint8 with ``S = ceil(diameter_px * (1 + 2 PRINT_MARGIN))``; the target's
    centre is exactly at ((S-1)/2, (S-1)/2).
    """
    if not diameter_px > 0:
        raise ValueError(f"diameter must be positive, got {diameter_px}")
    side = int(math.ceil(diameter_px * (1 + 2 * PRINT_MARGIN)))
    img = np.rint(render_target(code_id, side, diameter_px) * 255).astype(np.uint8)
    if label:
        scale = max(diameter_px / 900.0, 0.25)
        thick = max(int(round(scale * 2)), 1)
        text = str(int(code_id))
        (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
        margin_px = diameter_px * PRINT_MARGIN
        if th < margin_px * 0.6:
            org = (int(margin_px * 0.2), int(side - margin_px * 0.25))
            cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, 0, thick, cv2.LINE_AA)
    return img


def check_target_size(diameter_m: float, px_per_m: float) -> None:
    """Refuse a target image too large to draw or too small to hold its 24 sectors.

    Raises
    ------
    ValueError
        Not positive and finite, over :data:`MAX_TARGET_PX` a side, or under :data:`MIN_TARGET_PX` across.
    """
    if not (np.isfinite(diameter_m) and diameter_m > 0 and np.isfinite(px_per_m) and px_per_m > 0):
        raise ValueError(f"--diameter and --px-per-m must be positive and finite, got {diameter_m:g} and {px_per_m:g}")
    side = diameter_m * px_per_m * (1 + 2 * PRINT_MARGIN)
    if side > MAX_TARGET_PX:
        raise ValueError(f"--diameter {diameter_m:g} m at --px-per-m {px_per_m:g} makes an image of {side:.3g} px a "
                         f"side; at most {MAX_TARGET_PX} (drawing takes about 50 bytes a pixel): lower --px-per-m")
    if diameter_m * px_per_m < MIN_TARGET_PX:
        raise ValueError(f"--diameter {diameter_m:g} m at --px-per-m {px_per_m:g} is {diameter_m * px_per_m:.3g} px "
                         f"across; at least {MIN_TARGET_PX} px are needed to draw the 24 sectors")


def write_png(code_id: int, diameter_m: float, px_per_m: float, out_dir: str | os.PathLike) -> Path:
    """Write ``out_dir/coded24_<id>.png`` (outer diameter exactly ``diameter_m * px_per_m`` px).

    The PNG carries its resolution (pixels per metre) so that printing at 100 % keeps the size.
    """
    check_target_size(diameter_m, px_per_m)
    img = target_image(code_id, diameter_m * px_per_m)
    path = Path(out_dir) / f"{CODED_FAMILY}_{int(code_id)}.png"
    ok, buf = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover
        raise OSError(f"cannot encode {path}")
    atomic_write_bytes(path, _with_phys_chunk(buf.tobytes(), px_per_m))
    return path


def _with_phys_chunk(png: bytes, px_per_m: float) -> bytes:
    """Insert a pHYs chunk (pixels per metre) after IHDR."""
    import struct
    import zlib

    ppm = int(round(px_per_m))
    body = b"pHYs" + struct.pack(">IIB", ppm, ppm, 1)
    chunk = struct.pack(">I", 9) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)
    ihdr_end = 8 + 4 + 4 + 13 + 4
    return png[:ihdr_end] + chunk + png[ihdr_end:]


def _svg_target(code_id: int, cx: float, cy: float, D: float) -> list[str]:
    """SVG elements of one target centred at (cx, cy) (SVG units, y down), outer diameter D."""
    R = D / 4.0
    bits = bits_from_id(code_id)
    parts = [f'<circle cx="{cx:.4f}" cy="{cy:.4f}" r="{CODE_R * R:.4f}" fill="white"/>']
    step = 2 * math.pi / N_SECTORS

    def pt(r, a):  # target frame (y up) -> SVG (y down)
        return cx + r * math.cos(a), cy - r * math.sin(a)

    for k, b in enumerate(bits):
        if b:
            continue
        a0, a1 = k * step, (k + 1) * step
        p0, p1 = pt(CODE_R * R, a0), pt(CODE_R * R, a1)
        q1, q0 = pt(TEMPLATE_R * R, a1), pt(TEMPLATE_R * R, a0)
        parts.append(
            f'<path d="M {p0[0]:.4f} {p0[1]:.4f} A {CODE_R * R:.4f} {CODE_R * R:.4f} 0 0 0 {p1[0]:.4f} {p1[1]:.4f} '
            f'L {q1[0]:.4f} {q1[1]:.4f} A {TEMPLATE_R * R:.4f} {TEMPLATE_R * R:.4f} 0 0 1 {q0[0]:.4f} {q0[1]:.4f} Z" '
            'fill="black"/>'
        )
    parts.append(f'<circle cx="{cx:.4f}" cy="{cy:.4f}" r="{BLACK_R * R:.4f}" fill="black"/>')
    parts.append(f'<circle cx="{cx:.4f}" cy="{cy:.4f}" r="{WHITE1_R * R:.4f}" fill="white"/>')
    r = DISC_R * R
    s0, s1 = pt(r, 0.0), pt(r, 1.5 * math.pi)
    parts.append(
        f'<path d="M {cx:.4f} {cy:.4f} L {s0[0]:.4f} {s0[1]:.4f} A {r:.4f} {r:.4f} 0 1 0 {s1[0]:.4f} {s1[1]:.4f} Z" '
        'fill="black"/>'
    )
    return parts


def write_svg(code_id: int, diameter_m: float, out_dir: str | os.PathLike) -> Path:
    """Write ``out_dir/coded24_<id>.svg`` at physical size (millimetres), id printed outside the ring."""
    D = diameter_m * 1000.0
    side = D * (1 + 2 * PRINT_MARGIN)
    c = side / 2.0
    font = max(D * 0.05, 2.0)
    body = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{side:.3f}mm" height="{side:.3f}mm" '
        f'viewBox="0 0 {side:.4f} {side:.4f}">',
        f'<rect x="0" y="0" width="{side:.4f}" height="{side:.4f}" fill="white"/>',
        *_svg_target(code_id, c, c, D),
        f'<text x="{D * PRINT_MARGIN * 0.2:.3f}" y="{side - D * PRINT_MARGIN * 0.25:.3f}" font-family="sans-serif" '
        f'font-size="{font:.2f}" fill="black">{CODED_FAMILY} {int(code_id)}</text>',
        "</svg>",
    ]
    path = Path(out_dir) / f"{CODED_FAMILY}_{int(code_id)}.svg"
    atomic_write_text(path, "\n".join(body) + "\n")
    return path


def write_sheet_pdf(code_ids: list[int], diameter_m: float, path: str | os.PathLike,
                    page_mm: tuple[float, float] = (210.0, 297.0)) -> int:
    """A print-ready PDF (A4 by default) with the targets at exact scale, as many pages as needed.

    Returns
    -------
    int
        Number of pages.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages
    from matplotlib.patches import Circle, Wedge

    from indoorpose.markers.sheets import draw_cut_marks, draw_scale_bar

    D = diameter_m * 1000.0
    R = D / 4.0
    W, H = page_mm
    border = 10.0
    cell = D * (1 + 2 * PRINT_MARGIN)
    if cell > W - 2 * border or cell > H - 2 * border - 8:
        # a large target: the white quiet zone shrinks from 20 % of D to 6 % (at least 6 mm), which
        # still keeps the coding ring clear of its neighbours and of the cut marks
        cell = D + 2 * max(0.06 * D, 6.0)
    cols = max(int((W - 2 * border) // cell), 1)
    rows = max(int((H - 2 * border - 8) // cell), 1)
    if cell > W - 2 * border or cell > H - 2 * border - 8:
        raise ValueError(f"a {D:.0f} mm target with its quiet zone ({cell:.0f} mm) does not fit on a {W:.0f} x "
                         f"{H:.0f} mm page within its {border:.0f} mm borders")
    per_page = cols * rows
    pages = [code_ids[i:i + per_page] for i in range(0, len(code_ids), per_page)]
    with OutputFile(path, binary=True) as fh, PdfPages(fh) as pdf:
        for page in pages:
            fig = plt.figure(figsize=(W / 25.4, H / 25.4))
            ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
            ax.set_xlim(0, W)
            ax.set_ylim(0, H)
            ax.set_aspect("equal")
            ax.axis("off")
            ax.text(border, H - border / 2 - 2, f"indoorpose {CODED_FAMILY} targets, outer diameter {D:.1f} mm "
                    "- print at 100 % (no scaling)", fontsize=7, va="center")
            for i, cid in enumerate(page):
                r, c = divmod(i, cols)
                cx = border + cell * (c + 0.5)
                cy = H - border - 8 - cell * (r + 0.5)
                bits = bits_from_id(cid)
                for k, b in enumerate(bits):
                    if not b:
                        ax.add_patch(Wedge((cx, cy), CODE_R * R, k * 15.0, (k + 1) * 15.0, width=R,
                                           facecolor="black", edgecolor="none"))
                ax.add_patch(Circle((cx, cy), BLACK_R * R, facecolor="black", edgecolor="none"))
                ax.add_patch(Circle((cx, cy), WHITE1_R * R, facecolor="white", edgecolor="none"))
                ax.add_patch(Wedge((cx, cy), DISC_R * R, 0.0, 270.0, facecolor="black", edgecolor="none"))
                ax.text(cx - cell / 2 + D * PRINT_MARGIN * 0.2, cy - cell / 2 + D * PRINT_MARGIN * 0.25,
                        str(int(cid)), fontsize=max(min(D * 0.12, 9), 4))
                draw_cut_marks(ax, cx - cell / 2, cy - cell / 2, cx + cell / 2, cy + cell / 2, min(3.0, D * 0.05))
            draw_scale_bar(ax, border, 4.0, f"page {pages.index(page) + 1}")
            pdf.savefig(fig)
            plt.close(fig)
    return len(pages)
