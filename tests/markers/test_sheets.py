"""Printable marker sheets: the printed page decodes to the requested ids at the requested size."""

import io

import cv2
import numpy as np
import pytest

from indoorpose.cli.main import main
from indoorpose.markers.detector import detect_markers
from indoorpose.markers.sheets import parse_ids, sheet_figures, tag_cells
from indoorpose.sitemap import SiteMap

DPI = 200


def _raster(fig) -> np.ndarray:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return cv2.imdecode(np.frombuffer(buf.getvalue(), np.uint8), cv2.IMREAD_GRAYSCALE)


@pytest.mark.parametrize("family,size_m", [("apriltag_36h11", 0.05), ("aruco_6x6_250", 0.04)])
def test_printed_page_decodes_at_true_scale(family, size_m):
    ids = [0, 7, 42, 99]
    fig = next(sheet_figures(family, ids, size_m, "a4"))
    img = _raster(fig)
    assert abs(img.shape[0] - 297 / 25.4 * DPI) <= 1 and abs(img.shape[1] - 210 / 25.4 * DPI) <= 1
    dets = detect_markers(img, [family])
    assert sorted(d.id for d in dets) == ids
    px_per_m = DPI / 0.0254
    for d in dets:
        sides = np.linalg.norm(np.roll(d.corners, -1, axis=0) - d.corners, axis=1)
        # the black square's side on paper within 1 px at 200 dpi (0.13 mm)
        assert np.all(np.abs(sides - size_m * px_per_m) < 1.5), sides / px_per_m


def test_scale_bar_is_100_mm():
    fig = next(sheet_figures("apriltag_36h11", [1], 0.05, "a4"))
    img = _raster(fig)
    # the bar is 1 mm thick, 6 mm above the bottom edge: its middle row's longest black run
    r = img.shape[0] - int(round(6.5 / 25.4 * DPI))
    black = np.r_[0, (img[r] < 100).astype(int), 0]
    starts, ends = np.flatnonzero(np.diff(black) == 1), np.flatnonzero(np.diff(black) == -1)
    longest = int(np.max(ends - starts))
    assert abs(longest / DPI * 25.4 - 100.0) < 0.3  # mm


def test_tag_cells_and_refusals():
    c = tag_cells("apriltag_36h11", 0)
    assert c.shape == (8, 8) and c[0].all() and c[:, 0].all()
    with pytest.raises(ValueError, match="ids 0-586, got 587"):
        tag_cells("apriltag_36h11", 587)
    with pytest.raises(ValueError, match="markers coded"):
        tag_cells("coded24", 1)
    assert parse_ids("0-3,7, 9") == [0, 1, 2, 3, 7, 9]
    for bad in ("3-1", "a", ""):
        with pytest.raises(ValueError, match="--ids"):
            parse_ids(bad)


def test_cli_sheet_and_template(tmp_path, capsys):
    pdf, tmpl = tmp_path / "sheet.pdf", tmp_path / "site.yaml"
    assert main(["markers", "apriltag", "--ids", "0-29", "--size", "0.16", "--out", str(pdf),
                 "--map-template", str(tmpl)]) == 0
    assert pdf.read_bytes()[:5] == b"%PDF-" and pdf.read_bytes().count(b"/Type /Page\n") + \
        pdf.read_bytes().count(b"/Type /Page ") >= 1
    site = SiteMap.load(tmpl)
    assert sorted(m.id for m in site) == list(range(30)) and {m.size for m in site} == {0.16}
    assert main(["markers", "apriltag", "--ids", "0", "--size", "0.25", "--out", str(tmp_path / "big.pdf")]) == 2
    assert "does not fit on a4" in capsys.readouterr().err
    assert not (tmp_path / "big.pdf").exists()
    assert main(["markers", "aruco", "--family", "aruco_4x4_50", "--ids", "0-60", "--size", "0.03",
                 "--out", str(tmp_path / "a.pdf")]) == 2
    assert "--ids: '0-60' is out of range (the family has ids 0-49)" in capsys.readouterr().err


def test_coded_sheet_and_template(tmp_path, capsys):
    from indoorpose.markers.coded_codes import codebook

    ids = [str(int(c)) for c in codebook()[:3]]
    out = tmp_path / "coded"
    assert main(["markers", "coded", *ids, "--diameter", "0.08", "--px-per-m", "500", "--out", str(out), "--sheet",
                 "--map-template", str(out / "site.yaml")]) == 0
    site = SiteMap.load(out / "site.yaml")
    assert [m.id for m in site] == [int(i) for i in ids] and {m.family for m in site} == {"coded24"}
    assert {m.size for m in site} == {0.08}
    assert (out / "coded24_sheet.pdf").read_bytes()[:5] == b"%PDF-"
