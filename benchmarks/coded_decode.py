"""Coded targets on rendered images: decode rate, wrong ids, centre accuracy, occlusion.

Targets of the recommended code book seen at 0-60 degrees, image diameter 30-300 px
(log-uniform; the diameter is the ellipse's major axis), Gaussian noise sigma 5 grey levels,
blur sigma 0-1 px, an illumination gradient. Two targets per 1280x720 frame, side by side (so
that even 300 px targets with their white paper never overlap).
Targets (issue 3): decode rate >= 99 % of fully visible targets, 0 wrong ids in >= 2000
targets, centre RMS <= 0.15 px after bias correction.

Both detectors run on the same frames: ours and seed 000's contour pipeline as printed
(``SeedCodedDetector``; its rule of at least four targets per image is off here, since a frame holds
two: it is a condition for the resection, not for finding a target).

    python benchmarks/coded_decode.py [--targets 2000] [--occlusion 0,0.3,1] [--detectors ours,seed] [--json OUT]
"""

from __future__ import annotations

import sys

import numpy as np
from _util import parser, single_core, table, write_json


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--targets", type=int, default=2000)
    p.add_argument("--occlusion", default="0,0.5", help="occluder probabilities to run, comma-separated")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--detectors", default="ours,seed", help="detectors to run on the same frames: ours, seed")
    args = p.parse_args()
    single_core()
    from indoorpose.camera import Camera
    from indoorpose.markers.coded_codes import codebook
    from indoorpose.markers.coded_detector import CodedTargetDetector
    from indoorpose.markers.coded_seed_detector import SeedCodedDetector, SeedDetectorConfig
    from indoorpose.sim.render import Renderer, RenderOptions
    from indoorpose.sitemap import Marker, SiteMap

    cam = Camera(1000.0, 1000.0, 639.5, 359.5, (), 1280, 720)
    book = codebook()
    available = {"ours": CodedTargetDetector(), "seed": SeedCodedDetector(config=SeedDetectorConfig(min_targets=1))}
    names = [n.strip() for n in args.detectors.split(",")]
    unknown = [n for n in names if n not in available]
    if unknown:
        p.error(f"--detectors: unknown {', '.join(unknown)} (choose from ours, seed)")
    results = {}
    for occ in [float(x) for x in args.occlusion.split(",")]:
        rng = np.random.default_rng(args.seed)
        recs_by: dict = {n: [] for n in names}
        rendered = 0
        while rendered < args.targets:
            # two targets side by side, each with its own tilt and size
            markers, info = [], []
            codes = rng.choice(book, 2, replace=False)
            for k, code in enumerate(codes):
                diam = float(np.exp(rng.uniform(np.log(30), np.log(300))))
                angle = float(rng.uniform(0, 60))
                dist = 3.0
                D = diam * dist / cam.fx
                u = 320 + 640 * k + rng.uniform(-60, 60)
                v = 360 + rng.uniform(-80, 80)
                ray = np.array([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0])
                c = ray / np.linalg.norm(ray) * dist
                # tilt the target's normal by `angle` away from the line of sight, in a random direction
                los = -c / np.linalg.norm(c)
                t = np.cross(los, rng.normal(size=3))
                t /= np.linalg.norm(t)
                n = np.cos(np.deg2rad(angle)) * los + np.sin(np.deg2rad(angle)) * t
                up = np.cross(n, rng.normal(size=3))
                up /= np.linalg.norm(up)
                markers.append(Marker.from_geometry(int(code), "coded24", c, D, n, up))
                info.append((diam, angle))
            opts = RenderOptions(noise_std=5.0, blur_sigma=float(rng.uniform(0, 1)), gradient=0.3, texture=0.0,
                                 occlusion_probability=occ)
            view = Renderer(SiteMap(markers), cam, opts).render(np.eye(3), np.zeros(3), rng)
            visible = set(view.fully_visible(cam.width, cam.height, margin=1.0))
            rendered += sum(m.key in view.centers for m in markers)
            for name in names:
                _score(available[name].detect(view.image), markers, info, view, visible, recs_by[name])
        for name in names:
            results[(name, occ)] = recs_by[name]
    rows, out = [], {}
    for (name, occ), recs in results.items():
        clean = [r for r in recs if r["visible"] and not r["occluded"]]
        occl = [r for r in recs if r["occluded"]]
        wrong = sum(r["wrong"] for r in recs)
        err = np.array([r["err_px"] for r in clean if r["decoded"]] or [np.nan])
        err_u = np.array([r["err_unc_px"] for r in clean if r["decoded"]] or [np.nan])
        rate = np.mean([r["decoded"] for r in clean]) if clean else float("nan")
        # the same run re-weighted as if diameters were uniform (not log-uniform) in 30-300 px:
        # weight proportional to the diameter (ratio of the two densities)
        wts = np.array([r["diameter_px"] for r in clean])
        decoded = np.array([r["decoded"] for r in clean])
        rate_uniform = float(np.sum(wts * decoded) / np.sum(wts)) if clean else float("nan")
        rate_occ = np.mean([r["decoded"] for r in occl]) if occl else float("nan")
        rows.append([name, f"{occ:.2f}", len(recs), len(clean), f"{100 * rate:.2f}%", f"{100 * rate_uniform:.2f}%",
                     len(occl),
                     "-" if not occl else f"{100 * rate_occ:.1f}%", wrong, f"{np.sqrt(np.mean(err**2)):.3f}",
                     f"{np.sqrt(np.mean(err_u**2)):.3f}"])
        key = f"{name}/{occ:.2f}"
        out[key] = {"detector": name, "targets": len(recs), "fully_visible_unoccluded": len(clean), "decode_rate": rate,
                             "decode_rate_uniform_diameter": rate_uniform,
                             "occluded": len(occl), "decode_rate_occluded": rate_occ, "wrong_ids": wrong,
                             "centre_rms_px": float(np.sqrt(np.mean(err**2))),
                             "centre_rms_uncorrected_px": float(np.sqrt(np.mean(err_u**2)))}
        # by bin, unoccluded
        bins = []
        for lo, hi in ((30, 45), (45, 70), (70, 120), (120, 300.1)):
            for alo, ahi in ((0, 30), (30, 45), (45, 60.1)):
                sel = [r for r in clean if lo <= r["diameter_px"] < hi and alo <= r["angle_deg"] < ahi]
                if sel:
                    bins.append([f"{lo}-{int(hi)}", f"{alo}-{int(ahi)}", len(sel),
                                 f"{100 * np.mean([r['decoded'] for r in sel]):.1f}%"])
        out[key]["bins"] = bins
    print("Coded targets on rendered 1280x720 frames: 0-60 deg, 30-300 px, noise 5, blur 0-1 px, gradient 0.3")
    print("decode rate: diameters log-uniform in 30-300 px as drawn; 'if uniform': the same run re-weighted")
    print(table(["detector", "occluder p", "targets", "visible", "decode rate", "if uniform", "occluded",
                 "decoded (occl.)",
                 "wrong ids",
                 "centre_rms_px", "uncorrected_px"], rows))
    print("(seed: centre_rms_px is its moment centre, which carries the eccentricity bias; ours corrects it)")
    print("\ndecode rate by image diameter and viewing angle (no occluder, fully visible):")
    first = {name: next(v for v in out.values() if v["detector"] == name) for name in names}
    # the same targets in the same bins for every detector (records are per rendered target)
    merged = [b[:3] + [first[n]["bins"][i][3] for n in names] for i, b in enumerate(first[names[0]]["bins"])]
    print(table(["diameter_px", "angle_deg", "targets", *names], merged))
    write_json(args.json, out)
    return 0


def _score(found, markers, info, view, visible, recs) -> None:
    """Append one record per rendered target (decoded, wrong id, centre errors) and one per decode where no
    target is."""
    for m, (diam, angle) in zip(markers, info):
        t = view.centers.get(m.key)
        if t is None:
            continue
        # the rendered major axis is our "image diameter"
        hits = [d for d in found if np.linalg.norm(d.center - t) < max(3.0, 0.1 * diam)]
        rec = {"diameter_px": diam, "angle_deg": angle, "occluded": m.key in view.occluded,
               "visible": m.key in visible, "decoded": False, "wrong": False}
        for d in hits:
            if d.id == m.id:
                rec["decoded"] = True
                rec["err_px"] = float(np.linalg.norm(d.center - t))
                rec["err_unc_px"] = float(np.linalg.norm(d.center_uncorrected - t))
            else:
                rec["wrong"] = True
        recs.append(rec)
    # ids decoded where no target is: wrong too
    for d in found:
        if not any(np.linalg.norm(d.center - view.centers[m.key]) < 6 for m in markers if m.key in view.centers):
            recs.append({"diameter_px": 0, "angle_deg": 0, "occluded": False, "visible": False,
                         "decoded": False, "wrong": True})


if __name__ == "__main__":
    sys.exit(main())
