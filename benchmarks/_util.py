"""Benchmark helpers: single-core settings, table printing, JSON output."""

from __future__ import annotations

import argparse
import json
import os


def single_core() -> None:
    """Pin BLAS and OpenCV to one thread (set before heavy imports where possible)."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    import cv2

    cv2.setNumThreads(1)


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--json", metavar="OUT", help="also write the rows as JSON")
    return p


def table(headers, rows) -> str:
    from indoorpose.cli._common import format_table

    return format_table(headers, rows)


def write_json(path, payload) -> None:
    if path:
        with open(path, "w", encoding="utf-8") as fh:
            json.dump(payload, fh, indent=1)
