"""Print-ready marker sheets (AprilTag and ArUco families): vector PDF at true scale, with cut marks, id
labels and a 10 cm scale bar to check the printer; and a site-map template for the printed ids."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Generator, Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from indoorpose._io import OutputFile, atomic_write_text, excerpt
from indoorpose.markers.families import is_coded, opencv_dictionary_id

__all__ = ["PAPER_MM", "MAX_IDS", "parse_ids", "family_id_count", "tag_cells", "sheet_figures", "write_tag_sheet",
           "map_template_text",
           "draw_cut_marks", "draw_scale_bar"]

#: paper sizes (width, height), millimetres, portrait
PAPER_MM = {"a4": (210.0, 297.0), "a3": (297.0, 420.0), "letter": (215.9, 279.4)}

#: ids accepted without a family to bound them (the largest family, aruco_original, has 1024)
MAX_IDS = 100_000

MARGIN_MM = 6.0  # most printers print to within 4-5 mm of the edge
LABEL_MM = 6.0
BAR_MM = 14.0


def parse_ids(text: str, n_ids: int | None = None) -> list[int]:
    """``"0-29"``, ``"1,5,7-9"`` -> sorted unique ids; a clear error otherwise.

    Parameters
    ----------
    text : str
    n_ids : int, optional
        The family's number of ids: ids (and ranges) outside ``0 .. n_ids - 1`` are refused before
        any range is built, so ``0-99999999999`` costs nothing.
    """
    out: set[int] = set()
    limit = MAX_IDS if n_ids is None else int(n_ids)
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part:
                a, b = part.split("-", 1)
                lo, hi = int(a), int(b)
            else:
                lo = hi = int(part)
            if hi < lo or lo < 0:
                raise ValueError
        except ValueError:
            raise ValueError(f"--ids: {excerpt(part)} is not an id or a range like 0-29") from None
        if hi >= limit:
            what = f"the family has ids 0-{limit - 1}" if n_ids is not None else f"ids go up to {limit - 1}"
            raise ValueError(f"--ids: {excerpt(part)} is out of range ({what})")
        out.update(range(lo, hi + 1))
    if not out:
        raise ValueError("--ids: no ids given")
    return sorted(out)


def family_id_count(family: str) -> int:
    """How many ids an AprilTag / ArUco family has (587 for apriltag_36h11)."""
    return int(cv2.aruco.getPredefinedDictionary(opencv_dictionary_id(family)).bytesList.shape[0])


def tag_cells(family: str, marker_id: int) -> NDArray[np.bool_]:
    """The tag's cells, black border included, True = black, shape (n + 2, n + 2).

    Raises
    ------
    ValueError
        Unknown family, or an id the family does not have (names how many it has).
    """
    if is_coded(family):
        raise ValueError("coded24 targets are printed with 'indoorpose markers coded'")
    d = cv2.aruco.getPredefinedDictionary(opencv_dictionary_id(family))
    n_ids = d.bytesList.shape[0]
    if not 0 <= marker_id < n_ids:
        raise ValueError(f"{family} has ids 0-{n_ids - 1}, got {marker_id}")
    side = d.markerSize + 2
    img = cv2.aruco.generateImageMarker(d, int(marker_id), side, borderBits=1)
    return img < 128


def _layout(size_mm: float, paper: str) -> tuple[float, int, int]:
    if paper not in PAPER_MM:
        raise ValueError(f"--paper must be one of {', '.join(PAPER_MM)}, got {paper!r}")
    W, H = PAPER_MM[paper]
    quiet = max(size_mm / 10.0, 4.0)  # white quiet zone around the black square (0.8 of a 36h11 cell)
    cell_w = size_mm + 2 * quiet
    cell_h = cell_w + LABEL_MM
    cols = int((W - 2 * MARGIN_MM) // cell_w)
    rows = int((H - 2 * MARGIN_MM - BAR_MM) // cell_h)
    if cols < 1 or rows < 1:
        raise ValueError(f"a {size_mm:g} mm marker with its quiet zone ({cell_w:g} mm) does not fit on {paper} "
                         f"({W:g} x {H:g} mm, {MARGIN_MM:g} mm margins); use a larger --paper")
    return quiet, cols, rows


def draw_cut_marks(ax, x0: float, y0: float, x1: float, y1: float, length_mm: float = 3.0) -> None:
    """Cut marks: short grey lines pointing outwards from the corners of the box (page millimetres)."""
    for cx, sx in ((x0, -1), (x1, 1)):
        for cy, sy in ((y0, -1), (y1, 1)):
            ax.plot([cx, cx + sx * length_mm], [cy, cy], color="0.4", lw=0.3)
            ax.plot([cx, cx], [cy, cy + sy * length_mm], color="0.4", lw=0.3)


def draw_scale_bar(ax, x: float, y: float, note: str = "") -> None:
    """A 100 mm bar (1 mm thick, 10 mm ticks) with its label, lower left at (x, y) page millimetres."""
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((x, y), 100.0, 1.0, facecolor="black", edgecolor="none"))
    for t in range(0, 101, 10):
        ax.plot([x + t, x + t], [y + 1.0, y + 3.0], color="black", lw=0.4)  # above the bar: the bar is 100.0 mm
    ax.text(x + 102, y, "100 mm - print at 100 % (no fit-to-page)" + (f"; {note}" if note else ""),
            va="bottom", fontsize=6)


def sheet_figures(family: str, ids: Sequence[int], size_m: float, paper: str = "a4") -> Generator:
    """Matplotlib figures, one per page, 1 data unit = 1 mm on paper.

    Each marker is drawn as vector rectangles (exact edges at any printer resolution), in a white
    quiet zone with cut marks at its corners, its family, id and size printed below; every page has
    a 100 mm scale bar.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    if not (np.isfinite(size_m) and size_m > 0):
        raise ValueError(f"--size must be a positive side length in metres, got {size_m}")
    size = size_m * 1000.0
    quiet, cols, rows = _layout(size, paper)
    if not ids:
        raise ValueError("no marker ids to print")
    cells = {i: tag_cells(family, i) for i in ids}
    W, H = PAPER_MM[paper]
    per_page = cols * rows
    cell_w = size + 2 * quiet
    cell_h = cell_w + LABEL_MM
    x_off = (W - cols * cell_w) / 2
    for p in range(0, len(ids), per_page):
        fig = plt.figure(figsize=(W / 25.4, H / 25.4))
        ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
        ax.set_xlim(0, W)
        ax.set_ylim(0, H)
        ax.axis("off")
        for k, mid in enumerate(ids[p:p + per_page]):
            r, c = divmod(k, cols)
            x0 = x_off + c * cell_w + quiet
            y0 = H - MARGIN_MM - r * cell_h - quiet - size  # bottom of the black square
            b = cells[mid]
            n = b.shape[0]
            u = size / n
            for i in range(n):  # row i from the top
                for j in range(n):
                    if b[i, j]:
                        ax.add_patch(Rectangle((x0 + j * u, y0 + (n - 1 - i) * u), u, u, facecolor="black",
                                               edgecolor="none", antialiased=False))
            draw_cut_marks(ax, x0 - quiet, y0 - quiet, x0 + size + quiet, y0 + size + quiet)
            ax.text(x0 + size / 2, y0 - quiet - 1.0, f"{family}  id {mid}  ({size:g} mm)", ha="center", va="top",
                    fontsize=6)
        draw_scale_bar(ax, MARGIN_MM, MARGIN_MM, f"page {p // per_page + 1}, {paper.upper()}")
        yield fig
        plt.close(fig)


def write_tag_sheet(path: str | os.PathLike, family: str, ids: Sequence[int], size_m: float,
                    paper: str = "a4") -> int:
    """Write the sheet as a PDF (all pages), atomically; returns the number of pages.

    Parameters
    ----------
    path : path-like
        ``.pdf`` file.
    family : str
        ``apriltag_36h11``, ``aruco_6x6_250``, ... (site-map names).
    ids : sequence of int
    size_m : float
        Side of the black square, metres (the site map's ``size``).
    paper : {"a4", "a3", "letter"}
    """
    from matplotlib.backends.backend_pdf import PdfPages

    path = Path(path)
    pages_iter = sheet_figures(family, list(ids), size_m, paper)
    first = next(pages_iter)  # the layout and every id are checked before anything is written
    pages = 0
    try:
        with OutputFile(path, binary=True) as fh, PdfPages(fh) as pdf:
            pdf.savefig(first)
            pages = 1
            for fig in pages_iter:
                pdf.savefig(fig)
                pages += 1
    finally:
        pages_iter.close()
    return pages


def map_template_text(family: str, ids: Sequence[int], size_m: float) -> str:
    """A site-map YAML for the printed markers, to be completed with their surveyed poses.

    Every marker has its id, family and size; centre, normal and up are placeholders (centre at the
    origin, facing +x, top edge up) to be replaced by the survey (or by four ``corners``).
    """
    size_note = "outer diameter" if is_coded(family) else "side of the black square"
    lines = [f"# size: {size_note}, metres.",
             "# indoorpose site map template: replace each marker's center (metres, world frame), normal (the",
             "# direction it faces, out of the wall) and up (its top edge) with the surveyed values, or give",
             "# corners: [[x, y, z] x 4] (TL, TR, BR, BL seen from the front) instead of center/normal/up.",
             "markers:"]
    for i in ids:
        lines += [f"  - id: {int(i)}", f"    family: {family}", "    center: [0.0, 0.0, 0.0]  # placeholder: the "
                                                                "surveyed centre",
                  f"    size: {size_m:g}", "    normal: [1.0, 0.0, 0.0]", "    up: [0.0, 0.0, 1.0]"]
    return "\n".join(lines) + "\n"


def write_map_template(path: str | os.PathLike, family: str, ids: Sequence[int], size_m: float) -> None:
    """Write :func:`map_template_text` atomically."""
    atomic_write_text(path, map_template_text(family, ids, size_m))


__all__ += ["write_map_template"]
