"""Seed 004: compatible rough sets, rough-entropy and minimum-error thresholds, GIRC retrieval."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from indoorpose.imaging.threshold import (
    gaussian_boundary,
    gaussian_smooth,
    median_filter,
    minimum_error_threshold,
    otsu_threshold,
)
from indoorpose.retrieval.girc import GircConfig, GircIndex, describe, osr
from indoorpose.retrieval.rough_sets import (
    InformationSystem,
    granule_extrema,
    rough_entropy_curve,
    rough_entropy_threshold,
)


@st.composite
def systems(draw):
    n = draw(st.integers(1, 9))
    m = draw(st.integers(1, 4))
    cells = st.one_of(st.just("*"), st.integers(0, 2))
    rows = draw(st.lists(st.lists(cells, min_size=m, max_size=m), min_size=n, max_size=n))
    X = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    Y = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    return InformationSystem.from_rows(rows), np.array(X), np.array(Y)


def _loop_tolerance(system: InformationSystem) -> np.ndarray:
    c = system.codes
    n = len(c)
    R = np.zeros((n, n), bool)
    for x in range(n):
        for y in range(n):
            R[x, y] = all(c[x, a] == c[y, a] or c[x, a] < 0 or c[y, a] < 0 for a in range(c.shape[1]))
    return R


@given(systems())
@settings(max_examples=150, deadline=None)
def test_tolerance_relation_and_approximation_properties(sxy):
    """Seed 004 eqs. 2-11 and the listed properties, on random systems with missing values."""
    S, X, Y = sxy
    R = S.tolerance()
    U = np.ones(S.n_objects, bool)
    E = np.zeros(S.n_objects, bool)
    assert np.array_equal(R, _loop_tolerance(S))
    assert np.all(np.diag(R)) and np.array_equal(R, R.T)  # reflexive, symmetric (eq. 3)
    lo, up = S.lower, S.upper
    assert np.all(lo(X) <= X) and np.all(X <= up(X))  # apr(X) subset X subset upper(X)
    assert not lo(E).any() and not up(E).any()
    assert lo(U).all() and up(U).all()
    assert np.all(lo(X & Y) <= (lo(X) & lo(Y)))
    assert np.all((up(X) | up(Y)) <= up(X | Y))
    assert np.all((lo(X) | lo(Y)) <= lo(X | Y))
    assert np.all(up(X & Y) <= (up(X) & up(Y)))
    # duality: lower(X) = U - upper(U - X)
    assert np.array_equal(lo(X), ~up(~X))
    reg = S.regions(X)
    parts = reg["positive"].astype(int) + reg["negative"] + reg["boundary"]
    assert np.all(parts == 1)  # the three regions partition U
    acc = S.accuracy(X)
    assert 0.0 <= acc <= 1.0 and S.roughness(X) == pytest.approx(1.0 - acc)


def test_information_system_worked_example():
    # objects 0..3 on attributes colour, size; '*' is missing
    S = InformationSystem.from_rows([["red", "big"], ["red", "*"], ["blue", "big"], ["*", "small"]],
                                    attributes=["colour", "size"])
    assert [list(c) for c in S.tolerance_classes()] == [[0, 1], [0, 1, 3], [2], [1, 3]]
    X = [0, 1]
    assert list(np.flatnonzero(S.lower(X))) == [0]
    assert list(np.flatnonzero(S.upper(X))) == [0, 1, 3]
    assert S.accuracy(X) == pytest.approx(1 / 3)
    assert list(np.flatnonzero(S.lower(X, ["colour"]))) == []  # object 3's colour is missing
    with pytest.raises(ValueError, match="row 1 has 1 values"):
        InformationSystem.from_rows([["a", "b"], ["c"]])
    with pytest.raises(KeyError, match="no attribute 'weight'"):
        S.tolerance(["weight"])


def _two_class_image(rng, lo=70, hi=170, s1=12.0, s2=18.0, shape=(240, 320)):
    img = np.clip(rng.normal(hi, s2, shape), 0, 255)
    h, w = shape
    inner = (h - 2 * (h // 4), w - 2 * (w // 4))
    img[h // 4:3 * h // 4, w // 4:3 * w // 4] = np.clip(rng.normal(lo, s1, inner), 0, 255)
    return img.astype(np.uint8)


def test_rough_entropy_curve_against_a_granule_loop():
    rng = np.random.default_rng(2)
    img = _two_class_image(rng, shape=(48, 64))
    k = 4
    gmin, gmax = granule_extrema(img, k)
    re = rough_entropy_curve(gmin, gmax)
    for T in (40, 90, 120, 200):
        o_lo = o_up = b_lo = b_up = 0
        for i in range(0, 48, k):
            for j in range(0, 64, k):
                g = img[i:i + k, j:j + k]
                o_lo += g.max() <= T
                o_up += g.min() <= T
                b_lo += g.min() > T
                b_up += g.max() > T
        ro = 1 - o_lo / o_up if o_up else 0.0
        rb = 1 - b_lo / b_up if b_up else 0.0
        expect = -(math.e / 2) * ((ro * math.log(ro) if ro > 0 else 0) + (rb * math.log(rb) if rb > 0 else 0))
        assert re[T] == pytest.approx(expect, abs=1e-12)


def test_rough_entropy_threshold_splits_two_classes_and_refuses_constant_images():
    rng = np.random.default_rng(3)
    img = _two_class_image(rng)
    r = rough_entropy_threshold(img, 4)
    assert 70 < r.threshold < 170  # between the class means
    obj = img <= r.threshold
    # most of the dark rectangle is object, most of the rest is not
    assert obj[60:180, 80:240].mean() > 0.9 and obj[:50].mean() < 0.1
    c = rough_entropy_threshold(np.full((32, 32), 9, np.uint8))
    assert c.threshold is None and "constant image" in c.reason and np.all(c.entropy == 0)
    with pytest.raises(ValueError, match="smaller than one 8 x 8 granule"):
        rough_entropy_threshold(np.zeros((4, 4), np.uint8), 8)
    with pytest.raises(ValueError, match="integer grey levels"):
        rough_entropy_threshold(np.zeros((8, 8)), 2)


def test_minimum_error_threshold_is_the_gaussian_boundary_of_eq36():
    rng = np.random.default_rng(4)
    img = _two_class_image(rng, s1=10.0, s2=20.0)
    t = minimum_error_threshold(img)
    P = (120 * 160) / img.size
    # eq. 36 with the classes the image was drawn from (the dark rectangle is the object)
    tb = gaussian_boundary(70, 10.0, 170, 20.0, P)
    assert abs(t - tb) <= 3.0
    assert 70 < otsu_threshold(img) < 170
    assert minimum_error_threshold(np.full((10, 10), 50, np.uint8)) is None
    assert otsu_threshold(np.full((10, 10), 50, np.uint8)) is None
    # equal variances and priors: the midpoint
    assert gaussian_boundary(50, 10, 150, 10, 0.5) == pytest.approx(100.0)


def test_smoothing_filters():
    rng = np.random.default_rng(5)
    img = rng.integers(0, 256, (40, 50), dtype=np.uint8)
    g = gaussian_smooth(img, 1.5)
    assert g.shape == img.shape and g.std() < img.std()
    assert abs(float(g.mean()) - float(img.mean())) < 2.0
    m = median_filter(img, 3)
    i, j = 20, 25
    assert m[i, j] == np.median(img[i - 1:i + 2, j - 1:j + 2])
    with pytest.raises(ValueError, match="odd size"):
        median_filter(img, 4)


def _scene(rng, shape=(96, 128)):
    """A grey scene of random rectangles."""
    img = np.full(shape, 200, np.uint8)
    for _ in range(6):
        y, x = rng.integers(0, shape[0] - 20), rng.integers(0, shape[1] - 20)
        img[y:y + rng.integers(10, 40), x:x + rng.integers(10, 50)] = rng.integers(20, 120)
    return img


def test_girc_ranks_the_same_scene_first_and_round_trips(tmp_path):
    rng = np.random.default_rng(6)
    scenes = [_scene(rng) for _ in range(30)]
    db = GircIndex.from_images(scenes, names=[f"s{i}.png" for i in range(30)],
                               poses=np.arange(90.0).reshape(30, 3))
    for i in (0, 7, 29):
        noisy = np.clip(scenes[i] + rng.normal(0, 6, scenes[i].shape), 0, 255).astype(np.uint8)
        r = db.query(noisy, k=5)
        assert r.index[0] == i and r.names[0] == f"s{i}.png"
        assert np.all(np.diff(r.similarity) <= 0) and 0 <= r.similarity[-1] <= r.similarity[0] <= 1
        assert np.array_equal(r.poses[0], db.poses[i])
    # identical image: OSR 1; vectorized database scores equal the pairwise function
    q = describe(scenes[3])
    assert osr(q, q) == 1.0
    sims, _ = db.similarities(q)
    assert np.allclose(sims, [osr(q, describe(s)) for s in scenes])
    db.save(tmp_path / "db.npz")
    db2 = GircIndex.load(tmp_path / "db.npz")
    assert db2.names == db.names and np.array_equal(db2.lower, db.lower) and np.array_equal(db2.poses, db.poses)
    assert np.array_equal(db2.query(scenes[3]).index, db.query(scenes[3]).index)


def test_girc_circular_shift_finds_a_rotated_panorama():
    rng = np.random.default_rng(7)
    pans = [_scene(rng, (32, 256)) for _ in range(20)]
    db = GircIndex.from_images(pans, config=GircConfig(mask_granule=8))
    rotated = np.roll(pans[5], 64, axis=1)  # a quarter turn = 8 mask columns
    r = db.query(rotated, k=1, circular=True)
    assert r.index[0] == 5 and r.similarity[0] == pytest.approx(1.0) and r.shift[0] in (-8 % 32, 8)
    # over a large database the coarse-to-fine search gives the exhaustive search's answers
    big = GircIndex.from_images([_scene(rng, (32, 256)) for _ in range(60)] * 20 + pans, config=GircConfig())
    q = describe(np.roll(pans[11], 24, axis=1))  # 3 mask columns: not on the coarse grid of every 4th shift
    fast = big.query(q, k=3, circular=True)
    sim, shift = big.similarities(q, circular=True)
    assert len(big) > GircIndex.COARSE_ABOVE
    assert fast.index[0] == len(big) - 20 + 11 and fast.similarity[0] == pytest.approx(sim.max())
    assert fast.shift[0] == shift[fast.index[0]]


def test_girc_bad_input():
    rng = np.random.default_rng(8)
    with pytest.raises(ValueError, match="at least one image"):
        GircIndex([])
    with pytest.raises(ValueError, match="b.png: image .* differs"):
        GircIndex.from_images([_scene(rng), _scene(rng, (64, 64))], names=["a.png", "b.png"])
    flat = np.full((96, 128), 128, np.uint8)
    db = GircIndex.from_images([_scene(rng), flat])
    assert db.thresholds[1] == -1  # a constant image is indexed with an empty object
    with pytest.raises(ValueError, match="no object to compare: constant image"):
        db.query(flat)
    assert db.query(_scene(rng)).similarity[-1] == 0.0  # similar to nothing, no division by zero
    with pytest.raises(ValueError, match="differs from the database"):
        db.query(_scene(rng, (64, 64)))


def test_retrieval_cli_index_query_and_bad_input(tmp_path, capsys):
    import cv2

    from indoorpose.cli.main import main

    rng = np.random.default_rng(9)
    d = tmp_path / "imgs"
    d.mkdir()
    scenes = [_scene(rng) for _ in range(5)]
    for i, sc in enumerate(scenes):
        cv2.imwrite(str(d / f"{i:02d}.png"), sc)
    cv2.imwrite(str(d / "05.png"), np.full((96, 128), 90, np.uint8))  # constant
    cv2.imwrite(str(d / "06.png"), np.zeros((40, 40), np.uint8))  # another size
    (d / "07.png").write_bytes(b"not an image")
    poses = tmp_path / "poses.csv"
    poses.write_text("x,y,phi\n" + "".join(f"{i},{-i},0.5\n" for i in range(8)))
    db = tmp_path / "db.npz"
    # skipped images are listed and the database written: exit 0; --strict makes a skip a failure
    assert main(["retrieval", "index", str(d), "--poses", str(poses), "--out", str(db), "--strict"]) == 1
    capsys.readouterr()
    assert main(["retrieval", "index", str(d), "--poses", str(poses), "--out", str(db)]) == 0
    got = capsys.readouterr()
    err = got.err
    assert "05.png: constant image" in err
    assert "06.png: image is 40x40, the first was 128x96; skipped (one database holds images of one size)" in err
    assert "07.png: not a readable image" in err
    assert f"wrote {db} and {db}.json" in got.out and (tmp_path / "db.npz.json").is_file()
    assert main(["retrieval", "query", str(d / "03.png"), "--db", str(db), "-k", "2", "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["answers"][0]["image"].endswith("03.png") and out["answers"][0]["similarity"] == 1.0
    assert out["answers"][0]["pose"] == [3.0, -3.0, 0.5]
    assert main(["retrieval", "query", str(d / "05.png"), "--db", str(db)]) == 2
    assert "no object to compare" in capsys.readouterr().err
    assert main(["retrieval", "query", str(d / "06.png"), "--db", str(db)]) == 2
    assert "differs from the database" in capsys.readouterr().err
    (tmp_path / "short.csv").write_text("x,y,phi\n0,0,0\n")
    assert main(["retrieval", "index", str(d), "--poses", str(tmp_path / "short.csv"), "--out", str(db)]) == 2
    assert "8 images but 1 pose rows" in capsys.readouterr().err


def test_girc_hints_give_the_heading_of_a_rotated_view():
    """A store view taken at a node's position but turned by 90 degrees: the hint's heading follows."""
    from indoorpose.experiments.retrieval_experiments import girc_hints
    from indoorpose.filters.appearance import ReferenceGraph, sector_features
    from indoorpose.sim.store import StoreConfig, Viewing, make_store, make_tour, render_panoramas
    from indoorpose.sim.store_world import grey_panoramas

    rng = np.random.default_rng(3)
    plan = make_store(rng, StoreConfig(width_m=24.0, height_m=18.0, cross_aisles=3, open_blocks=1))
    teach = make_tour(plan, rng, 150.0, cover=True)
    graph = ReferenceGraph.teach(teach.truth, sector_features(render_panoramas(plan, teach.truth, Viewing(), rng), 16))
    cfg = GircConfig(granule=2, mask_granule=2)
    index = GircIndex.from_images(list(grey_panoramas(render_panoramas(plan, graph.poses, Viewing(), rng))),
                                  poses=graph.poses, config=cfg)
    found = 0
    for i in (5, 40, 90):
        pose = graph.poses[i].copy()
        pose[2] += math.pi / 2
        grey = grey_panoramas(render_panoramas(plan, pose[None], Viewing(pixel_noise=0.0), rng))[0]
        # the node's own best shift is the quarter turn (64 mask columns a turn)
        sim, shift = index.similarities(describe(grey, cfg), circular=True)
        assert shift[i] == 16
        h = girc_hints(index, grey, k=5)
        near = np.hypot(*(h[:, :2] - pose[:2]).T) < 2.0
        if near.any():
            found += 1
            j = int(np.argmax(near))
            assert abs(np.angle(np.exp(1j * (h[j, 2] - pose[2])))) < 0.3  # the hint carries the turned heading
    assert found >= 2  # measured: 2 of 3 (GIRC is a weak place recognizer here; see the retrieval experiment)


def test_mcl_pose_hints_inject_samples_around_them():
    from indoorpose.filters.appearance import ReferenceGraph
    from indoorpose.filters.omniview import HintConfig, MCLConfig, OmniviewMCL, ProposalConfig

    rng = np.random.default_rng(0)
    poses = np.column_stack([np.linspace(0, 20, 60), np.zeros(60), np.zeros(60)])
    graph = ReferenceGraph(poses, rng.uniform(0, 1, (60, 16, 3)))
    mcl = OmniviewMCL(graph, MCLConfig(n_samples=1000, hints=HintConfig(share=0.2),
                                       proposal=ProposalConfig(start="uniform")), np.random.default_rng(1))
    hint = np.array([[12.0, 0.0, np.nan]])
    drawn = mcl.draw_around(np.array([[12.0, 0.0, 1.0], [3.0, 0.0, np.nan]]), 400)
    assert np.allclose(drawn[::2, 2].mean(), 1.0, atol=0.05) and np.std(drawn[1::2, 2]) > 1.0
    mcl.step(np.zeros(3), np.zeros(3), graph.features[36], hints=hint)
    # 200 samples were drawn around (12, 0) before the weighting; the view is node 36's, at x = 12.2
    near = np.hypot(*(mcl.particles[:, :2] - [12.0, 0.0]).T) < 1.0
    assert near.mean() > 0.2
    with pytest.raises(ValueError, match="hints must be finite poses"):
        mcl.draw_around(np.array([[np.nan, 0, 0]]), 3)
