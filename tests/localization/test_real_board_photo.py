"""A real photo, start to end, as ``docs/own-room.md`` walks through it: OpenCV's ChArUco tutorial photo (a printed
board of 17 ``DICT_6X6_250`` markers of 20 mm, four of them under a mouse) with the tutorial's camera file, from
``../shared/data/real`` (not part of the repository: skipped without it).

Known answers: OpenCV's ``solvePnP`` on the same corners (the board's geometry from ``cv2.aruco.CharucoBoard``),
the ids the mouse covers, and the factor between the marker's side (20 mm) and the square's (40 mm) that a user
writes by mistake.
"""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from indoorpose import Camera, Localizer, LocateConfig, ResectionConfig, SiteMap
from indoorpose.localization.photo_check import check_photo

DOCS = Path(__file__).resolve().parents[2] / "docs" / "own-room.md"


def _page_map() -> str:
    """The map the page writes (its here-document), so that the page and these tests hold one map."""
    return DOCS.read_text().split("cat > board.yaml <<'EOF'\n", 1)[1].split("\nEOF\n", 1)[0] + "\n"


@pytest.fixture(scope="module")
def board_photo(shared_data, tmp_path_factory):
    folder = shared_data / "real" / "opencv_contrib_aruco_tutorial"
    image = cv2.imread(str(folder / "chocclusion_original.jpg"))
    camera = Camera.load(folder / "tutorial_camera_params.yml")
    path = tmp_path_factory.mktemp("board") / "board.yaml"
    path.write_text(_page_map())
    return image, camera, SiteMap.load(path)


def _board():
    """The board in the photo, as OpenCV defines it."""
    return cv2.aruco.CharucoBoard((5, 7), 0.04, 0.02, cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250))


def _board_to_map(p: np.ndarray) -> np.ndarray:
    """OpenCV's board frame (x right, y down the board, z into it) to the page's map: the board on the wall x = 0,
    its top edge at z = 1 m, facing +x."""
    p = np.asarray(p, dtype=float).reshape(-1, 3)
    return np.column_stack([-p[:, 2], p[:, 0], 1.0 - p[:, 1]])


def test_the_pages_map_is_opencvs_charuco_board(board_photo):
    _, _, site = board_photo
    board = _board()
    for k, corners in zip(np.asarray(board.getIds()).ravel(), board.getObjPoints()):
        np.testing.assert_allclose(site.get("aruco_6x6_250", int(k)).corners, _board_to_map(corners), atol=1e-6)


def test_the_photo_locates_where_opencvs_solvepnp_puts_it(board_photo):
    image, camera, site = board_photo
    unit = Localizer(site, camera, LocateConfig(resection=ResectionConfig(weighting="unit"),
                                                max_sigma0_px=float("inf"))).locate(image)
    tukey = Localizer(site, camera).locate(image)
    assert unit.ok and tukey.ok
    assert sorted(int(d.id) for d in unit.detections) == [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 12, 15]
    # the same corners, the same model: OpenCV's Levenberg-Marquardt finds the same minimum
    world = np.concatenate([site.get(d.family, int(d.id)).corners for d in unit.detections])
    pixels = np.concatenate([d.corners for d in unit.detections]).astype(np.float64)
    ok, rvec, tvec = cv2.solvePnP(world, pixels, camera.K, camera.dist_coeffs,
                                  flags=cv2.SOLVEPNP_ITERATIVE)
    R, _ = cv2.Rodrigues(rvec)
    opencv_center = (-R.T @ tvec).ravel()
    assert ok and np.linalg.norm(unit.camera_center - opencv_center) < 1e-4
    # OpenCV's whole pipeline (its detector's corners, the board's points): the same place to a millimetre
    board = _board()
    corners, ids, _ = cv2.aruco.ArucoDetector(board.getDictionary()).detectMarkers(image)
    ids = np.asarray(ids).ravel()
    obj = board.getObjPoints()
    world = _board_to_map(np.concatenate([np.asarray(obj[i]) for i in ids]))
    ok, rvec, tvec = cv2.solvePnP(world, np.concatenate([c.reshape(4, 2) for c in corners]), camera.K,
                                  camera.dist_coeffs, flags=cv2.SOLVEPNP_ITERATIVE)
    R, _ = cv2.Rodrigues(rvec)
    assert ok and np.linalg.norm(tukey.camera_center - (-R.T @ tvec).ravel()) < 1e-3
    np.testing.assert_allclose(tukey.camera_center, [0.399, 0.137, 0.611], atol=2e-3)  # what the page shows
    assert tukey.position_std_m.max() < 5e-3


def test_check_finds_the_square_written_as_the_marker_and_the_covered_markers(board_photo, tmp_path):
    image, camera, site = board_photo
    path = tmp_path / "wrong.yaml"
    path.write_text(_page_map().replace("size: 0.02", "size: 0.04"))
    bad = check_photo(image, SiteMap.load(path), camera, name="chocclusion_original.jpg", map_name="wrong.yaml")
    assert not bad.result.ok
    size = [f for f in bad.findings if f.kind == "size"]
    assert len(size) == 1 and "they fit at 0.020 m" in size[0].message
    factor = float(re.search(r"are ([\d.]+) times the size", size[0].message).group(1))
    assert 0.48 < factor < 0.52  # 20 mm markers written as 40 mm squares
    good = check_photo(image, site, camera, name="chocclusion_original.jpg", map_name="board.yaml")
    assert good.result.ok and not [f for f in good.findings if f.kind == "size"]
    hidden = [f for f in good.findings if f.kind == "not-seen"]
    assert len(hidden) == 1 and sorted(i for _, i in hidden[0].markers) == [11, 13, 14, 16]
