"""``humantrack import``: a recording older than a live server accepts, stored with its own times (issue 12.7)."""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

import pytest
from test_replay import OXFORD, Server


def humantrack(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "server.cli", *args], capture_output=True, text=True, timeout=300
    )


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The simulator's 50 m walk, stamped in November 2023."""
    folder = tmp_path_factory.mktemp("sim")
    out = humantrack("simulate", "--scenario", "paper_line", "-o", str(folder))
    assert out.returncode == 0, out.stderr
    return folder


def test_an_old_recording_is_imported_with_its_own_times_paired_and_tracked(
    sim: Path, tmp_path: Path
) -> None:
    db = tmp_path / "data" / "h.db"
    out = humantrack("import", str(sim / "phone.jsonl"), "--uwb", str(sim / "uwb_fixes.csv"), "--db", str(db))
    assert out.returncode == 0, out.stdout + out.stderr
    server = Server(tmp_path)  # a server started afterwards on the same file shows the session
    server.start()
    try:
        (session,) = server.get("/api/v1/sessions")
        with open(sim / "truth.csv") as f:
            truth = list(csv.DictReader(f))
        assert abs(session["started_ns"] - int(truth[0]["time_ns"])) < 10**8  # its own times, in 2023
        assert session["n_samples"] == 15579
        (person,) = server.get("/api/v1/persons")
        assert person["device_id"] == session["device_id"] and person["tag_id"] == "tag1"
        track = server.get(f"/api/v1/sessions/{session['id']}/track.geojson")["features"]
        last = track[-1]["geometry"]["coordinates"]
        assert math.hypot(last[0] - float(truth[-1]["x"]), last[1] - float(truth[-1]["y"])) < 2.0
        report = server.get(f"/api/v1/sessions/{session['id']}/report.json")
        assert report["data_quality"]["uwb"]["count"] == 777
    finally:
        server.stop()
    again = humantrack("import", str(sim / "phone.jsonl"), "--db", str(db))
    assert again.returncode == 3 and "already stored" in again.stdout and "--session" in again.stdout


def test_a_recording_in_a_clock_since_boot_is_refused_with_the_replay_command(tmp_path: Path) -> None:
    out = humantrack("import", str(OXFORD), "--db", str(tmp_path / "h.db"))
    assert out.returncode == 2
    assert (
        "not wall-clock times" in out.stdout
        and "humantrack replay FILE --server URL --time now" in out.stdout
    )
