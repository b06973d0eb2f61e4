import json

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from indoorpose.camera import Camera
from indoorpose.markers.coded import CODE_R, render_target, target_image, target_value
from indoorpose.markers.coded_codes import (
    CODEBOOK_DISTANCE,
    bits_from_id,
    code_string,
    codebook,
    id_from_bits,
    id_from_code_string,
    max_run,
    min_distance,
    rotate,
    transitions,
)
from indoorpose.markers.coded_detector import CodeDictionary, CodedTargetDetector, centre_from_concentric_conics
from indoorpose.sim import Renderer, RenderOptions, look_at
from indoorpose.sitemap import Marker, SiteMap

BOOK = codebook()
CAM = Camera(1000.0, 1000.0, 639.5, 359.5, (), 1280, 720)


def test_codebook_properties():
    assert len(BOOK) == 2894
    assert min_distance(BOOK) >= CODEBOOK_DISTANCE >= 3
    assert transitions(BOOK).min() >= 4 and max_run(BOOK).max() <= 8


def test_every_code_round_trips_through_bits_and_decoder():
    d = CodeDictionary()
    known = np.ones(24, bool)
    for c in BOOK:
        bits = bits_from_id(int(c))
        assert id_from_bits(bits) == c
        assert id_from_code_string(code_string(int(c))) == c
        assert d.decode(bits, known).code_id == c


def test_decoder_corrects_one_error_and_never_miscorrects_three():
    d = CodeDictionary()
    rng = np.random.default_rng(0)
    known = np.ones(24, bool)
    for c in rng.choice(BOOK, 300, replace=False):
        bits = bits_from_id(int(c))
        flip = rng.choice(24, 3, replace=False)
        one = bits.copy()
        one[flip[0]] ^= 1
        r = d.decode(one, known)
        assert r.code_id == c and r.errors == 1
        for k in (2, 3):
            bad = bits.copy()
            bad[flip[:k]] ^= 1
            assert d.decode(bad, known).code_id is None  # detected, never another code
        erased = known.copy()
        erased[flip[:2]] = False
        assert d.decode(bits, erased).code_id == c
        # one sector of baseline error is absorbed
        turned = np.roll(bits, -1)
        assert d.decode(turned, known).code_id == c


def test_id_is_msb_first():
    assert id_from_code_string("100000000000000000000000") == 1 << 23
    assert code_string(1) == "0" * 23 + "1"
    assert rotate(np.uint32(1 << 23), 1) == 1
    with pytest.raises(ValueError):
        id_from_code_string("0101")


def test_design_layers():
    c = int(BOOK[7])
    bits = bits_from_id(c)
    # sector k at angle 15 k + 7.5 deg, radius 1.5 R
    a = np.deg2rad(np.arange(24) * 15 + 7.5)
    np.testing.assert_array_equal(target_value(1.5 * np.cos(a), 1.5 * np.sin(a), c), bits)
    assert target_value(np.array(0.6), np.array(0.0), c) == 0  # black ring
    assert target_value(np.array(0.4), np.array(0.0), c) == 1  # white ring
    assert target_value(np.array(0.1), np.array(-0.1), c) == 1  # the missing quarter
    assert target_value(np.array(-0.1), np.array(0.1), c) == 0  # the 3/4 disc
    assert target_value(np.array(2.1), np.array(0.0), c) == 1  # outside


def test_printed_png_centre_and_diameter():
    img = target_image(int(BOOK[3]), 201.0, label=False)
    h, w = img.shape
    dark = (255 - img.astype(float))
    # the black ring is centred on ((w-1)/2, (h-1)/2): moments of the ring annulus
    yy, xx = np.mgrid[0:h, 0:w]
    r = np.hypot(xx - (w - 1) / 2, yy - (h - 1) / 2)
    ring = (r > 0.52 * 201 / 4) & (r < 0.73 * 201 / 4)
    cx = (dark * ring * xx).sum() / (dark * ring).sum()
    cy = (dark * ring * yy).sum() / (dark * ring).sum()
    assert abs(cx - (w - 1) / 2) < 0.01 and abs(cy - (h - 1) / 2) < 0.01
    # nothing dark beyond the outer diameter
    assert dark[r > 201 / 2 + 1].max() == 0


def _view(code, angle_deg, diameter_px, rng, blur=0.5, noise=5.0, occlude=0.0):
    D = 0.2
    dist = CAM.fx * D / diameter_px
    m = Marker.from_geometry(int(code), "coded24", [0, 0, 0], D, [0, 0, 1], [0, 1, 0])
    a, az = np.deg2rad(angle_deg), rng.uniform(0, 2 * np.pi)
    S = dist * np.array([np.sin(a) * np.cos(az), np.sin(a) * np.sin(az), np.cos(a)])
    R = look_at(S, [0, 0, 0], world_up=(0, 1, 0), roll=rng.uniform(-np.pi, np.pi))
    opts = RenderOptions(noise_std=noise, blur_sigma=blur, gradient=0.2, texture=0, occlusion_probability=occlude)
    return Renderer(SiteMap([m]), CAM, opts).render(R, S, rng), m


@pytest.mark.parametrize("angle, diameter", [(0, 120), (30, 80), (45, 150), (60, 200), (20, 50)])
def test_rendered_target_decodes_at_several_poses(angle, diameter):
    rng = np.random.default_rng(angle + diameter)
    det = CodedTargetDetector()
    for code in rng.choice(BOOK, 3, replace=False):
        view, m = _view(code, angle, diameter, rng)
        found = det.detect(view.image)
        assert [d.id for d in found] == [int(code)]
        assert np.linalg.norm(found[0].center - view.centers[m.key]) < 0.3


def test_bias_correction_reduces_centre_error_at_50_degrees():
    rng = np.random.default_rng(5)
    det = CodedTargetDetector()
    err, err_unc = [], []
    for code in rng.choice(BOOK, 6, replace=False):
        view, m = _view(code, 50, 250, rng, noise=2.0)
        d = det.detect(view.image)[0]
        t = view.centers[m.key]
        err.append(np.linalg.norm(d.center - t))
        err_unc.append(np.linalg.norm(d.center_uncorrected - t))
    assert np.mean(err) < 0.15 < np.mean(err_unc)
    assert np.mean(err) < 0.25 * np.mean(err_unc)


def test_a_target_outside_the_dictionary_is_returned_as_rejected_with_its_centre():
    rng = np.random.default_rng(8)
    code = int(BOOK[10])
    view, m = _view(code, 20, 150, rng)
    full = CodedTargetDetector().detect_all(view.image)
    assert [d.id for d in full.found] == [code] and full.rejected == []
    other = CodedTargetDetector(codes=[int(c) for c in BOOK[:5]]).detect_all(view.image)
    assert other.found == [] and len(other.rejected) == 1
    assert np.linalg.norm(other.rejected[0].center - view.centers[m.key]) < 0.5
    assert other.rejected[0].reason


def test_one_detector_serves_two_threads():
    """detect() keeps no state between calls: two threads sharing one detector get the serial results."""
    from concurrent.futures import ThreadPoolExecutor

    rng = np.random.default_rng(9)
    images = [_view(code, rng.uniform(0, 45), rng.uniform(60, 160), rng)[0].image
              for code in rng.choice(BOOK, 8, replace=False)]
    det = CodedTargetDetector()
    serial = [[(d.id, tuple(d.center)) for d in det.detect(img)] for img in images]
    with ThreadPoolExecutor(2) as pool:
        parallel = list(pool.map(lambda img: [(d.id, tuple(d.center)) for d in det.detect(img)], images * 2))
    assert parallel == serial * 2


def test_concentric_conics_give_the_projected_centre():
    # circles of radius 1 and 2 at the origin of a plane, seen through a homography
    H = np.array([[300.0, 40.0, 500.0], [-20.0, 250.0, 300.0], [0.3, 0.2, 1.0]])
    Hi = np.linalg.inv(H)
    C1 = Hi.T @ np.diag([1.0, 1.0, -1.0]) @ Hi
    C2 = Hi.T @ np.diag([1.0, 1.0, -4.0]) @ Hi
    c = centre_from_concentric_conics(C1, C2)
    np.testing.assert_allclose(c, [500.0, 300.0], atol=1e-8)


@pytest.mark.slow
def test_occluded_rings_give_no_wrong_id():
    rng = np.random.default_rng(11)
    det = CodedTargetDetector()
    wrong = decoded = 0
    for code in rng.choice(BOOK, 40, replace=False):
        view, m = _view(code, rng.uniform(0, 50), rng.uniform(60, 200), rng, occlude=1.0)
        for d in det.detect(view.image):
            decoded += 1
            wrong += d.id != int(code)
    assert wrong == 0


@given(st.integers(0, 2**31 - 1), st.sampled_from(["blank", "checker", "noise", "blobs"]))
@settings(max_examples=30, deadline=None)
def test_no_detections_in_images_without_targets(seed, kind):
    rng = np.random.default_rng(seed)
    h, w = 240, 320
    if kind == "blank":
        img = np.full((h, w), rng.integers(0, 256), np.uint8)
    elif kind == "checker":
        s = int(rng.integers(4, 40))
        yy, xx = np.mgrid[0:h, 0:w]
        img = (((xx // s) + (yy // s)) % 2 * 255).astype(np.uint8)
    elif kind == "noise":
        img = rng.integers(0, 256, (h, w)).astype(np.uint8)
    else:
        img = np.full((h, w), 200, np.uint8)
        for _ in range(30):
            cv2.circle(img, tuple(int(v) for v in rng.integers(0, [w, h])), int(rng.integers(2, 30)),
                       int(rng.integers(0, 120)), -1 if rng.random() < 0.5 else int(rng.integers(1, 5)))
    assert CodedTargetDetector().detect(img) == []


def test_site_map_accepts_codes(tmp_path):
    path = tmp_path / "site.yaml"
    path.write_text(
        "markers:\n"
        '  - code: "110000000111000111000001"\n    family: coded24\n    center: [9.383, 9.407, 7.701]\n'
        "    size: 0.2\n    normal: [0, 0, 1]\n    up: [0, 1, 0]\n"
        f"  - id: {int(BOOK[0])}\n    family: coded24\n    center: [1, 1, 1]\n    size: 0.2\n"
        "    normal: [0, 0, 1]\n    up: [0, 1, 0]\n"
    )
    site = SiteMap.load(path)
    assert site.get("coded24", id_from_code_string("110000000111000111000001")) is not None
    bad = tmp_path / "bad.yaml"
    bad.write_text('markers:\n  - code: "1100"\n    family: coded24\n    center: [0, 0, 0]\n    size: 0.2\n'
                   "    normal: [0, 0, 1]\n    up: [0, 1, 0]\n")
    with pytest.raises(ValueError, match="marker 1 .*24 characters"):
        SiteMap.load(bad)


def test_markers_cli_list_and_write(tmp_path, capsys):
    from indoorpose.cli.main import main

    assert main(["markers", "coded", "--list", "--format", "json"]) == 0
    ids = json.loads(capsys.readouterr().out)
    assert ids == [int(c) for c in BOOK]
    # the table: the first 20 codes and how many more; --all: every code
    assert main(["markers", "coded", "--list"]) == 0
    short = capsys.readouterr().out
    assert f"... and {len(BOOK) - 20} more" in short and str(int(BOOK[19])) in short
    assert main(["markers", "coded", "--list", "--all"]) == 0
    full = capsys.readouterr().out.splitlines()
    assert len(full) == len(BOOK) + 3 and full[-1].split()[0] == str(int(BOOK[-1]))
    out = tmp_path / "t"
    assert main(["markers", "coded", str(ids[5]), "--diameter", "0.1", "--px-per-m", "2000", "--out", str(out),
                 "--sheet"]) == 0
    png = cv2.imread(str(out / f"coded24_{ids[5]}.png"), cv2.IMREAD_GRAYSCALE)
    assert png.shape == (280, 280)  # 200 px target + 2 x 20 % margin
    assert (out / f"coded24_{ids[5]}.svg").read_text().startswith("<svg")
    assert (out / "coded24_sheet.pdf").read_bytes()[:4] == b"%PDF"
    found = CodedTargetDetector().detect(png)
    assert [d.id for d in found] == [ids[5]]
    np.testing.assert_allclose(found[0].center, [139.5, 139.5], atol=0.05)


def test_render_target_matches_value_function():
    img = render_target(int(BOOK[1]), 64, 50.0, supersample=1)
    c, R = 31.5, 50.0 / 4
    vv, uu = np.mgrid[0:64, 0:64]
    expected = target_value((uu - c) / R, -(vv - c) / R, int(BOOK[1]))
    np.testing.assert_array_equal(img, expected.astype(np.float32))
    assert np.all(img[np.hypot(uu - c, vv - c) > CODE_R * R + 1] == 1.0)


def test_locate_with_a_mixed_map_and_coded_detect_cli(tmp_path, capsys):
    from indoorpose.cli.main import main
    from indoorpose.localization.localize import Localizer
    from indoorpose.sim import bc129_room, seed002_camera
    from indoorpose.sim.sites import bc129_mixed_site

    site, cam = bc129_mixed_site(), seed002_camera()
    S = np.array([2.6, 3.3, 1.67])
    view = Renderer(site, cam, RenderOptions(noise_std=2.0), room=bc129_room()).render(look_at(S, [0, 3.3, 1.6]), S)
    res = Localizer(site, cam).locate(view.image)
    coded = [m for m in res.markers if m.family == "coded24" and m.used]
    assert res.ok and coded
    assert res.n_points == 4 * sum(m.used and m.family != "coded24" for m in res.markers) + len(coded)
    assert np.linalg.norm(res.camera_center - S) < 0.01
    # an unknown code is reported, not used
    keep = [m for m in site if m.id != coded[0].id]
    res2 = Localizer(SiteMap(keep), cam).locate(view.image)
    note = {m.id: m for m in res2.markers}[coded[0].id]
    assert not note.used and "unknown code" in note.note
    img = tmp_path / "v.png"
    cv2.imwrite(str(img), view.image)
    assert main(["detect", str(img), "--family", "coded24", "--format", "json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    ids = {d["id"] for d in rec["detections"]}
    assert {m.id for m in coded} <= ids and all("ellipse" in d for d in rec["detections"])


def test_coded_ids_beyond_24_bits_are_refused(tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("id,family,x,y,z,size,nx,ny,nz,ux,uy,uz\n16777216,coded24,0,0,0,0.2,0,0,1,0,1,0\n")
    with pytest.raises(ValueError, match="line 2: coded24 id must be below 2\\^24"):
        SiteMap.load(path)


def test_markers_cli_refuses_short_codes(tmp_path, capsys):
    from indoorpose.cli.main import main

    assert main(["markers", "coded", "0101", "--diameter", "0.1", "--px-per-m", "1000", "--out", str(tmp_path)]) == 2
    assert "24 characters" in capsys.readouterr().err
    assert main(["detect", str(tmp_path), "--family", "coded25"]) == 2
    assert "coded24" in capsys.readouterr().err


def _frontal_targets(n, diameter_m=0.45, seed=0):
    cam = Camera(1000.0, 1000.0, 639.5, 359.5, (), 1280, 720)
    rng = np.random.default_rng(seed)
    codes = rng.choice(codebook(), n, replace=False)
    ms = [Marker.from_geometry(int(c), "coded24", np.array([-1.2 + 0.8 * (k % 4), -0.4 + 0.8 * (k // 4), 3.0]),
                               diameter_m, [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]) for k, c in enumerate(codes)]
    view = Renderer(SiteMap(ms), cam, RenderOptions(noise_std=2.0, blur_sigma=0.5)).render(np.eye(3), np.zeros(3), rng)
    return ms, view


def test_the_seeds_detector_reads_frontal_targets_and_needs_four():
    from indoorpose.markers.coded_seed_detector import SeedCodedDetector, circularity
    from indoorpose.markers.detector import DetectorConfig, MarkerDetector

    assert circularity(np.pi * 4.0, 2 * np.pi * 2.0) == pytest.approx(1.0)
    ms, view = _frontal_targets(8)
    found = SeedCodedDetector().detect(view.image)
    truth = {m.id: view.centers[m.key] for m in ms}
    # frontal 150 px targets: most are read, none with a wrong id; the moment centre is the true centre
    assert len(found) >= 4 and all(d.id in truth for d in found)
    for d in found:
        assert np.linalg.norm(d.center - truth[d.id]) < 0.5
    # selectable through the detector settings, on the same image
    via = MarkerDetector(["coded24"], DetectorConfig(coded_detector="seed")).detect(view.image)
    assert {d.id for d in via} == {d.id for d in found} and all(d.backend == "coded-seed" for d in via)
    # "no less than four" contours: with three targets in the image the seed's calculation stops
    ms3, view3 = _frontal_targets(3, seed=1)
    assert SeedCodedDetector().detect(view3.image) == []
    assert CodedTargetDetector().detect(view3.image)  # ours finds them
    with pytest.raises(ValueError, match="coded_detector"):
        DetectorConfig(coded_detector="theirs")  # type: ignore[arg-type]


@pytest.mark.parametrize("radius", [20, 35, 50, 75, 100])
def test_the_seeds_circularity_of_a_digitized_disc_is_one_and_of_a_square_is_not(radius):
    # eq. 2 measures the shape, not its pixel staircase: a disc within 0.98-1.0, inside the seed's 0.9-1.1 (the
    # chain's own length gave 0.87-0.89 here), a square near pi / 4, an ellipse of axis ratio 0.5 below 0.9
    from indoorpose.markers.coded_seed_detector import circularity, contour_length

    def e_of(draw):
        img = np.zeros((2 * radius + 40, 2 * radius + 40), np.uint8)
        draw(img, radius + 20)
        c = cv2.findContours(img, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)[0][0]
        return circularity(cv2.contourArea(c), contour_length(c)), circularity(cv2.contourArea(c),
                                                                                cv2.arcLength(c, True))

    disc, disc_chain = e_of(lambda im, c: cv2.circle(im, (c, c), radius, 255, -1))
    assert 0.975 <= disc <= 1.0 and disc_chain < 0.9
    square, _ = e_of(lambda im, c: cv2.rectangle(im, (c - radius, c - radius), (c + radius, c + radius), 255, -1))
    assert 0.78 <= square <= 0.84
    flat, _ = e_of(lambda im, c: cv2.ellipse(im, (c, c), (radius, radius // 2), 30, 0, 360, 255, -1))
    assert flat < 0.9


@pytest.mark.parametrize("diameter_px", [100, 150, 200])
def test_the_seeds_detector_reads_every_clean_frontal_target(diameter_px):
    # issue 39's check of the seed's method on its easy case: 8 frontal targets, no noise, each read by its id
    from indoorpose.markers.coded_seed_detector import SeedCodedDetector

    cam = Camera(1000.0, 1000.0, 639.5, 359.5, (), 1280, 720)
    rng = np.random.default_rng(diameter_px)
    codes = rng.choice(codebook(), 8, replace=False)
    d_m = diameter_px / 1000.0 * 3.0  # at 3 m, 1000 px focal length
    ms = [Marker.from_geometry(int(c), "coded24", np.array([-1.2 + 0.8 * (k % 4), -0.4 + 0.8 * (k // 4), 3.0]),
                               d_m, [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]) for k, c in enumerate(codes)]
    view = Renderer(SiteMap(ms), cam, RenderOptions(noise_std=0.0, blur_sigma=0.5)).render(np.eye(3), np.zeros(3), rng)
    found = SeedCodedDetector().detect(view.image)
    assert sorted(d.id for d in found) == sorted(m.id for m in ms)


def test_coded_blunders_draws_trials_per_position_and_kind_and_refuses_none():
    from indoorpose.execution import ExecutionConfig
    from indoorpose.experiments.coded_studies import KINDS, METHODS, run_coded_blunders

    result = run_coded_blunders(seed=3, trials=1, execution=ExecutionConfig("serial"))
    # one draw per camera position: seed 000's 4 positions of experiment 1 and 12 stations of experiment 2
    assert [(r["layout"], r["kind"], r["trials"]) for r in result.rows] == (
        [("exp1", k, 4) for k in KINDS] + [("exp2", k, 12) for k in KINDS])
    assert all(r["Tukey (ours)"]["failed"] == 0 for r in result.rows)  # (the seed's per-coordinate rule fails some)
    assert set(METHODS) <= set(result.rows[0])
    with pytest.raises(ValueError, match="trials must be at least 1"):
        run_coded_blunders(trials=0)
