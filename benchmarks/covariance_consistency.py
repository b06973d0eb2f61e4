"""Is the reported pose covariance honest? RMS of error / reported std per axis, and the mean NEES, on rendered walks
against their truth, for the covariance model before this change (a 0.3 px a-priori sigma) and now (sigma0 pooled
with 0.03 px, times 0.9, plus a common image-scale error of 5e-5: ``ResectionConfig``'s defaults).

    python benchmarks/covariance_consistency.py [--walks 3] [--frames 180] [--first-seed 0] [--json OUT]

A consistent covariance gives RMS(error / std) = 1 on every axis and a mean NEES of 6 (the 6 pose dimensions);
the target is 0.8-1.25 per axis. Axes: position x, y, z (m) and rotation about the map's x, y, z (rad), the order
of ROS's PoseWithCovariance. Walks: ``simulate walk`` (seed 002's room BC129, 44 tags, wide-angle lens), seeds 0..,
pixel noise 2-4 and 1-6 grey levels alternately; frames tracked as ``track`` does (keyframes every 15) and, as
``locate`` does, each one in full.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import parser, single_core, table, write_json  # noqa: E402


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--walks", type=int, default=3)
    p.add_argument("--frames", type=int, default=180)
    p.add_argument("--first-seed", type=int, default=0,
                   help="the walks' seeds start here (0-2 calibrated the defaults; 3 on are walks it never saw)")
    args = p.parse_args()
    single_core()
    from scipy.spatial.transform import Rotation

    from indoorpose.localization.localize import Localizer, LocateConfig
    from indoorpose.pipeline.marker_tracker import TrackerConfig
    from indoorpose.pipeline.track import TrackConfig, track_frames
    from indoorpose.readers.sources import MemorySource
    from indoorpose.sim.sequences import bc129_walk
    from indoorpose.solvers.resection import ResectionConfig

    models = {"before: 0.3 px prior": ResectionConfig(sigma_prior_px=0.3, prior_dof=1e12, covariance_scale=1.0),
              "now: pooled x 0.9 + scale 5e-5": ResectionConfig()}

    rows, payload = [], []
    for w in range(args.first_seed, args.first_seed + args.walks):
        noise = (2.0, 4.0) if w % 2 == 0 else (1.0, 6.0)
        site, cam, frames = bc129_walk(args.frames, np.random.default_rng(w), noise_range=noise)
        print(f"walk {w}: {len(frames)} frames rendered", file=sys.stderr)
        for mode, full_every in (("track", 15), ("locate", 1)):
            for name, rc in models.items():
                loc = Localizer(site, cam, LocateConfig(resection=rc))
                E, S, nees = [], [], []
                for tf in track_frames(MemorySource([f.image for f in frames], [f.stamp_s for f in frames]), loc,
                                       TrackConfig(tracker=TrackerConfig(full_every=full_every))):
                    r = tf.result
                    if not r.ok:
                        continue
                    f = frames[tf.index]
                    e = np.r_[r.camera_center - f.camera_center,
                              Rotation.from_matrix(np.asarray(r.R_world_to_cam).T @ f.R_world_to_cam).as_rotvec()]
                    C = r.pose_covariance()
                    E.append(e)
                    S.append(np.sqrt(np.diag(C)))
                    nees.append(float(e @ np.linalg.solve(C, e)))
                z = np.sqrt(np.mean((np.array(E) / np.array(S)) ** 2, axis=0))
                med = float(np.median(nees))
                rows.append([f"walk {w} ({noise[0]:g}-{noise[1]:g})", mode, name, *[f"{v:.2f}" for v in z],
                             f"{np.mean(nees):.1f}", f"{med:.1f}", len(E)])
                payload.append({"walk": w, "noise": noise, "mode": mode, "model": name, "rms_z": z.tolist(),
                                "nees_mean": float(np.mean(nees)), "nees_median": med, "frames": len(E)})
    print(table(["walk (noise)", "mode", "covariance", "x", "y", "z", "rx", "ry", "rz", "NEES mean", "median", "n"],
                rows))
    now = [r for r in payload if r["model"].startswith("now") and r["mode"] == "track"]
    allz = np.array([r["rms_z"] for r in now])
    print(f"now, track: RMS(error/std) from {allz.min():.2f} to {allz.max():.2f} over every axis and walk "
          f"(target 0.8-1.25); NEES mean {np.mean([r['nees_mean'] for r in now]):.1f} (6 expected)")
    write_json(args.json, payload)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
