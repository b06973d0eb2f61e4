"""A map check's outputs: ``health.json``, the table printed, the updated site map (every change commented with its
evidence) and the plan view."""

from __future__ import annotations

import json
import os

import numpy as np
import yaml

from indoorpose._io import atomic_write_text
from indoorpose.maphealth.check import STATUSES, MapHealth
from indoorpose.sitemap import SiteMap
from indoorpose.tables import format_table

__all__ = ["write_report", "health_table", "write_updated_map", "plot_health"]


def write_report(health: MapHealth, path: str | os.PathLike) -> None:
    """Write ``health.json`` atomically."""
    atomic_write_text(path, json.dumps(health.to_dict(), indent=1) + "\n")


def health_table(health: MapHealth, all_markers: bool = False) -> str:
    """The table of the markers, most urgent first (``ok`` and ``unseen`` ones only with ``all_markers``), and a
    line of counts."""
    order = {s: i for i, s in enumerate(STATUSES)}
    rows = []
    for m in sorted(health.markers, key=lambda m: (order[m.status], m.family, m.id)):
        if not all_markers and m.status in ("ok", "unseen"):
            continue
        mm = "" if m.displacement_m is None else f"{1000 * m.displacement_m:.1f}"
        rows.append([m.family, m.id, m.status, m.frames_seen, m.frames_in_view, mm,
                     "" if m.rotation_deg is None else f"{m.rotation_deg:.1f}",
                     "" if m.center_sigma_m is None else f"{1000 * m.center_sigma_m:.1f}",
                     "" if m.p_value is None else f"{m.p_value:.2g}",
                     "" if m.center_now is None else " ".join(f"{v:.3f}" for v in m.center_now)])
    counts = ", ".join(f"{n} {s}" for s, n in health.counts().items() if n)
    head = (f"map check: {health.frames} frames, {health.frames_located} located; {counts} "
            f"(false-alarm rate {health.config.alpha:g} per marker; survey sigma {1000 * health.config.map_sigma_m:g} "
            f"mm)")
    if not rows:
        return head
    table = format_table(["family", "id", "status", "seen", "in view", "moved mm", "turn deg", "sigma mm", "p",
                          "centre now (m)"], rows)
    return head + "\n" + table


def write_updated_map(health: MapHealth, site: SiteMap, path: str | os.PathLike) -> SiteMap:
    """Write the updated site map (YAML) atomically, each changed marker preceded by a comment saying why.

    Returns
    -------
    SiteMap
        What was written.
    """
    updated, changes = health.updated_site(site)
    lines = [f"# {site.name}, checked against {health.frames} frames by indoorpose map check:",
             "# moved and new markers at their estimated poses, missing ones left out (commented below)", "markers:"]
    for key, why in changes.items():
        if updated.get(*key) is None:
            lines.append(f"# {key[0]} {key[1]} {why}")
    for row, mk in zip(updated.to_dict()["markers"], updated):
        change = changes.get(mk.key)
        if change:
            lines.append(f"  # {change}")
        body = yaml.safe_dump([row], sort_keys=False, default_flow_style=None, width=200)
        lines.extend("  " + ln for ln in body.splitlines())
    atomic_write_text(path, "\n".join(lines) + "\n")
    return updated


def plot_health(health: MapHealth, site: SiteMap, path: str | os.PathLike):
    """The plan view: the map's markers, moved ones with an arrow to where they are now, missing ones crossed, new
    ones starred, and the camera path (x, y in metres)."""
    from indoorpose.figures import finish, legend_outside, subplots

    fig, ax = subplots(figsize=(8.0, 6.0))
    P = health.path
    if len(P):
        ax.plot(P[:, 0], P[:, 1], "-", color="0.6", lw=1, label="camera path")
    verdict = {(m.family, m.id): m for m in health.markers}
    ok = np.array([mk.center for mk in site if verdict.get(mk.key) is None
                   or verdict[mk.key].status in ("ok", "unseen", "insufficient")]).reshape(-1, 3)
    ax.plot(ok[:, 0], ok[:, 1], "s", color="tab:green", ms=5, label="in place (or no verdict)")
    styles = {"moved": ("o", "tab:red"), "suspect": ("o", "tab:orange"), "missing": ("X", "black"),
              "new": ("*", "tab:blue")}
    for status, (marker, colour) in styles.items():
        hs = health.by_status(status)
        if not hs:
            continue
        where = np.array([(h.center_map if h.center_map is not None else h.center_now) for h in hs])
        ax.plot(where[:, 0], where[:, 1], marker, color=colour, ms=9 if status != "new" else 12, ls="none",
                label=f"{status} ({len(hs)})")
        for h, xy in zip(hs, where):
            if status in ("moved", "suspect") and h.center_now is not None and h.center_map is not None:
                d = h.center_now - h.center_map
                # arrows drawn 10x longer than the move, so that centimetres show on a room's plan
                ax.annotate("", xy=(xy[0] + 10 * d[0], xy[1] + 10 * d[1]), xytext=(xy[0], xy[1]),
                            arrowprops=dict(arrowstyle="->", color=colour, lw=1.5))
            ax.annotate(f"{h.id}", (xy[0], xy[1]), textcoords="offset points", xytext=(5, 5), fontsize=8)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"map check: {health.frames_located} located frames (moves drawn 10x)")
    legend_outside(ax)
    return finish(fig, path)
