"""Seed 004 speed: rough-entropy threshold of a 640 x 480 image, and GIRC queries over 1,000 and 10,000 images.

Side by side in one run, on one core:
- the rough-entropy threshold (k = 4 granules: granule extrema, counts for every grey level, RE,
  argmax) against a straightforward loop over granules and grey levels (timed on a crop, scaled);
  target (issue 6): < 5 ms per 640 x 480 image;
- a GIRC query (precomputed lower/upper masks, OSR with every entry, top 5) over 1,000 and 10,000
  entries against a straightforward loop calling ``osr`` per entry (timed on 200, scaled), and
  beside the two baselines' queries on the same number of entries; target: <= 20 ms over 10,000.

    python benchmarks/retrieval_speed.py [--json OUT]
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from _util import parser, single_core, table, write_json


def _median_ms(fn, n: int) -> float:
    fn()
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)) * 1000


def _loop_rough_entropy(img: np.ndarray, k: int) -> int:
    h, w = img.shape[0] // k, img.shape[1] // k
    gran = [(img[i * k:(i + 1) * k, j * k:(j + 1) * k].min(), img[i * k:(i + 1) * k, j * k:(j + 1) * k].max())
            for i in range(h) for j in range(w)]
    best, arg = -1.0, 0
    for T in range(256):
        ol = sum(1 for lo, hi in gran if hi <= T)
        ou = sum(1 for lo, hi in gran if lo <= T)
        bl = sum(1 for lo, hi in gran if lo > T)
        bu = sum(1 for lo, hi in gran if hi > T)
        ro = 1 - ol / ou if ou else 0.0
        rb = 1 - bl / bu if bu else 0.0
        re = -(math.e / 2) * ((ro * math.log(ro) if ro > 0 else 0.0) + (rb * math.log(rb) if rb > 0 else 0.0))
        if re > best:
            best, arg = re, T
    return arg


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    args = p.parse_args()
    single_core()
    from indoorpose.retrieval.baselines import HistogramIndex, TinyImageIndex
    from indoorpose.retrieval.girc import GircConfig, GircIndex, describe, osr
    from indoorpose.retrieval.rough_sets import rough_entropy_threshold
    from indoorpose.sim.store import Viewing, make_store, omni_image_from_panorama, render_panoramas

    rng = np.random.default_rng(0)
    plan = make_store(np.random.default_rng(1))
    poses = np.column_stack([rng.uniform(3, 45, 100), rng.uniform(3, 40, 100), rng.uniform(-3, 3, 100)])
    pans = render_panoramas(plan, poses, Viewing(rows=32), np.random.default_rng(2))
    import cv2

    imgs = [cv2.cvtColor(omni_image_from_panorama(pp), cv2.COLOR_BGR2GRAY) for pp in pans]
    img = imgs[0]
    re_ms = _median_ms(lambda: rough_entropy_threshold(img, 4), 200)
    crop = img[:96, :128]
    t0 = time.perf_counter()
    _loop_rough_entropy(crop, 4)
    loop_ms = (time.perf_counter() - t0) * 1000 * (img.size / crop.size)
    cfg = GircConfig(mask_granule=8)
    desc_ms = _median_ms(lambda: describe(img, cfg), 50)
    objs = [describe(im, cfg) for im in imgs]
    rows = [["rough-entropy threshold 640x480, k=4 (vectorized)", f"{re_ms:.3f}", ""],
            ["rough-entropy threshold, loop over granules and levels (scaled)", f"{loop_ms:.1f}",
             f"{loop_ms / re_ms:.0f}x slower"],
            ["describe 640x480 (Gaussian, threshold, masks)", f"{desc_ms:.3f}", ""]]
    out = {"rough_entropy_ms": re_ms, "rough_entropy_loop_ms": loop_ms, "describe_ms": desc_ms, "query_ms": {}}
    q = objs[1]
    for n in (1000, 10000):
        db = GircIndex([objs[i % len(objs)] for i in range(n)], config=cfg)
        girc = _median_ms(lambda: db.query(q, 5), 20)
        sub = [objs[i % len(objs)] for i in range(200)]
        t0 = time.perf_counter()
        for o in sub:
            osr(q, o)
        loop = (time.perf_counter() - t0) * 1000 * n / 200
        hist = HistogramIndex([imgs[i % len(imgs)] for i in range(n)])
        tiny = TinyImageIndex([imgs[i % len(imgs)] for i in range(n)])
        h_ms = _median_ms(lambda: hist.query(imgs[1]), 20)
        t_ms = _median_ms(lambda: tiny.query(imgs[1]), 20)
        rows += [[f"GIRC query over {n:,} (precomputed masks)", f"{girc:.2f}", ""],
                 [f"  osr() per entry in a loop over {n:,} (scaled from "
                  f"200)", f"{loop:.1f}", f"{loop / girc:.0f}x slower"],
                 [f"  grey histogram intersection over {n:,}", f"{h_ms:.2f}", f"{h_ms / girc:.2f}x"],
                 [f"  tiny image correlation over {n:,}", f"{t_ms:.2f}", f"{t_ms / girc:.2f}x"]]
        out["query_ms"][str(n)] = {"girc": girc, "osr_loop": loop, "histogram": h_ms, "tiny": t_ms}
    # panoramas (24 x 128, 2 x 2 granules: a 12 x 64 grid) searched over every circular shift
    pcfg = GircConfig(granule=2, mask_granule=2)
    pg = [(0.299 * pp[..., 0] + 0.587 * pp[..., 1] + 0.114 * pp[..., 2]) for pp in
          render_panoramas(plan, poses, Viewing(), np.random.default_rng(3))]
    pobj = [describe(np.clip(np.rint(g * 255), 0, 255).astype(np.uint8), pcfg) for g in pg]
    for n in (1000, 10000):
        db = GircIndex([pobj[i % len(pobj)] for i in range(n)], config=pcfg)
        ms = _median_ms(lambda: db.query(pobj[1], 5, circular=True), 10)
        rows.append([f"GIRC circular query over {n:,} panoramas (64 shifts)", f"{ms:.2f}", ""])
        out["query_ms"][f"circular_{n}"] = ms
    print("Seed 004 retrieval speed, one core (median)")
    print(table(["what", "ms", "ratio"], rows))
    print(f"targets: rough-entropy threshold < 5 ms: {'met' if re_ms < 5 else 'NOT met'} ({re_ms:.2f} ms); "
          f"GIRC query over 10,000 <= 20 ms: {'met' if out['query_ms']['10000']['girc'] <= 20 else 'NOT met'} "
          f"({out['query_ms']['10000']['girc']:.2f} ms)")
    write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
