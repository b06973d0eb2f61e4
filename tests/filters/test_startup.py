"""Start-up without a person (seed 004 4.1-4.2): the atomic pose document and the UWB check."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from indoorpose._io import FileFormatError
from indoorpose.filters.startup import (
    SEED_STARTUP_COV,
    PoseRecordDoc,
    PoseWriter,
    StartupConfig,
    read_pose_document,
    startup_pose,
    write_pose_document,
)

COV = np.diag([0.01, 0.01, 0.003])


def test_pose_document_round_trip_and_a_crash_mid_write(tmp_path, monkeypatch):
    path = tmp_path / "pose.json"
    write_pose_document(path, 10.0, (1.0, 2.0, 0.5), COV)
    doc = read_pose_document(path)
    assert doc.stamp == 10.0 and doc.pose == (1.0, 2.0, 0.5) and np.allclose(doc.cov, COV)

    def crash(*_a, **_k):
        raise OSError("power cut")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(FileFormatError, match="pose.json: cannot write: power cut"):
        write_pose_document(path, 11.0, (9.0, 9.0, 0.0), COV)
    monkeypatch.undo()
    # the previous document survives whole, and no temporary file is left behind
    assert read_pose_document(path).pose == (1.0, 2.0, 0.5)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pose.json"]


def test_pose_document_bad_files_are_named(tmp_path):
    with pytest.raises(FileFormatError, match="no pose document"):
        read_pose_document(tmp_path / "none.json")
    (tmp_path / "half.json").write_text('{"format": "indoorpose-pose-1", "stamp": 1, "x": 2')
    with pytest.raises(FileFormatError, match="half.json: line 1: invalid JSON"):
        read_pose_document(tmp_path / "half.json")
    (tmp_path / "nof.json").write_text(json.dumps({"format": "indoorpose-pose-1", "stamp": 1, "x": 1, "y": 2}))
    with pytest.raises(FileFormatError, match="missing or bad field"):
        read_pose_document(tmp_path / "nof.json")
    with pytest.raises(ValueError, match="must be finite"):
        write_pose_document(tmp_path / "p.json", 0.0, (np.nan, 0, 0), COV)


def test_pose_writer_writes_periodically_and_at_shutdown(tmp_path):
    w = PoseWriter(tmp_path / "pose.json", period_s=1.0)
    wrote = [w.update(t, (t, 0.0, 0.0), COV) for t in np.arange(0, 3.05, 0.25)]
    assert sum(wrote) == 4  # t = 0, 1, 2, 3
    w.update(3.1, (3.1, 0.0, 0.0), COV)
    w.close()
    assert read_pose_document(tmp_path / "pose.json").pose[0] == pytest.approx(3.1)


def test_startup_rules():
    doc = PoseRecordDoc(100.0, (5.0, 5.0, 1.0), tuple(map(tuple, COV)))
    d = startup_pose(doc, np.array([5.05, 5.05]), now=200.0)
    assert d.source == "document" and np.allclose(d.pose, (5.0, 5.0, 1.0))
    d = startup_pose(doc, np.array([9.0, 5.0]), now=200.0)  # 4 m away: moved while off
    assert d.source == "uwb" and np.allclose(d.pose, (9.0, 5.0, 1.0)) and np.allclose(d.cov, SEED_STARTUP_COV)
    assert "moved while off" in d.reason
    old = startup_pose(doc, np.array([5.0, 5.0]), now=100.0 + 8 * 24 * 3600)
    assert old.source == "uwb" and np.isnan(old.pose[2]) and "old" in old.reason
    vague = PoseRecordDoc(100.0, (5.0, 5.0, 1.0), tuple(map(tuple, np.diag([1.0, 1.0, 0.1]))))
    assert "too uncertain" in startup_pose(vague, None, 200.0, StartupConfig()).reason
    assert startup_pose(vague, None, 200.0).source == "global"
    assert startup_pose(doc, None, 200.0).source == "document"
    assert startup_pose(None, np.array([np.nan, 1.0]), 0.0).source == "global"


@pytest.mark.slow
def test_startup_schemes_see_the_same_scans(monkeypatch):
    """Paired comparison: the four schemes on the moved robot's path get the same scans, in the same order, and the
    seed's as printed runs its standing rule ("below"), the others ours."""
    from indoorpose.experiments import startup_experiment as se
    from indoorpose.filters.lidar import LidarMCL

    runs: list[list] = []
    rules: list[str] = []
    real_update = LidarMCL.update

    def record(self, ranges):
        if "scans_seen" not in vars(self):
            self.scans_seen = []
            runs.append(self.scans_seen)
            rules.append(self.config.still_rule)
        self.scans_seen.append(np.asarray(ranges).tobytes())
        return real_update(self, ranges)

    monkeypatch.setattr(LidarMCL, "update", record)
    monkeypatch.setattr(se, "STAND", 3)
    se.run_startup(seed=2, quick=True)
    assert len(runs) == 10  # 2 repetitions x 5 schemes, the fifth on the path had the robot not been moved
    for r in (0, 5):
        assert runs[r] == runs[r + 1] == runs[r + 2] == runs[r + 3] != runs[r + 4]
        assert rules[r:r + 5] == ["below", "above", "above", "above", "above"]
