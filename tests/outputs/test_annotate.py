"""``locate --annotate DIR``: each photo drawn with its detections by use, the reprojected map and the status."""

import json

import cv2
import numpy as np

from indoorpose.cli.main import main
from indoorpose.outputs.annotate import USE_COLORS_BGR
from indoorpose.sim.sequences import bc129_walk


def _near(img, uv, bgr, radius=3, tol=40):
    """Whether a pixel within ``radius`` of ``uv`` has colour ``bgr`` (within ``tol`` per channel)."""
    u, v = (int(round(x)) for x in uv)
    patch = img[max(v - radius, 0):v + radius + 1, max(u - radius, 0):u + radius + 1].astype(int)
    return bool(np.any(np.all(np.abs(patch - np.array(bgr)) <= tol, axis=-1)))


def test_locate_annotate_draws_each_photo_and_a_failed_one_says_why(tmp_path, capsys):
    site, cam, frames = bc129_walk(3, np.random.default_rng(21))
    site.save(tmp_path / "site.yaml")
    cam.save(tmp_path / "cam.yaml")
    photos = []
    for f in frames:
        photos.append(tmp_path / f"p{f.index}.png")
        cv2.imwrite(str(photos[-1]), f.image)
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full_like(frames[0].image, 128))
    out = tmp_path / "drawn"
    args = ["locate", *map(str, photos), str(blank), "--map", str(tmp_path / "site.yaml"), "--camera",
            str(tmp_path / "cam.yaml"), "--format", "json", "--annotate", str(out)]
    assert main(args) == 1  # the blank photo fails
    cap = capsys.readouterr()
    recs = [json.loads(x) for x in cap.out.splitlines()]
    assert "4 annotated photo(s) in" in cap.err
    assert sorted(p.name for p in out.iterdir()) == ["blank.png", "p0.png", "p1.png", "p2.png"]
    for f, rec in zip(frames, recs):
        img = cv2.imread(str(out / f"p{f.index}.png"))
        assert img.shape[:2] == f.image.shape[:2] and rec["status"] == "ok"
        used = [(m["family"], m["id"]) for m in rec["markers"] if m["used"] and m["weight"] >= 0.5]
        assert used
        for key in used:  # the marker's corners (the rendering's truth), drawn in the colour of its use
            assert all(_near(img, uv, USE_COLORS_BGR["used"]) for uv in f.corners[key])
        # the same pixels in the photo itself are grey
        assert not _near(cv2.cvtColor(f.image, cv2.COLOR_GRAY2BGR), f.corners[used[0]][0], USE_COLORS_BGR["used"],
                         tol=20)
    failed = cv2.imread(str(out / "blank.png"))
    assert recs[-1]["status"] == "failed"
    # the status line in red at the top-left, on a grey photo
    assert np.any(np.all(np.abs(failed[:40, :400].astype(int) - [40, 40, 230]) <= 30, axis=-1))
    # on a dark ground that reads on any photo: the grey 128 darkened to 38 around the letters
    assert np.median(failed[:8, :300]) == 38 and np.median(failed[200:400, 600:800]) == 128
    assert main([*args[:-1], str(tmp_path / "p0.png")]) == 2  # an input photo is not an output folder
    assert "--annotate" in capsys.readouterr().err
    # nor is the folder of the input photos: the photo drawn would be read as an input next time
    assert main(["locate", str(tmp_path), *args[-8:-1], str(tmp_path)]) == 2
    assert "is inside the input folder" in capsys.readouterr().err
