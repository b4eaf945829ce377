"""The bench's textbook EKF baseline (server/cli/bench_textbook.py) tracks a simulated walk."""

from __future__ import annotations

import numpy as np

from loggers import sim
from server.cli import bench_textbook
from server.cli.bench_scenarios import make_scenario
from tracker.formats import read_track


def test_textbook_ekf_follows_the_fixes_of_a_simulated_walk(tmp_path):
    rec = sim.simulate(make_scenario("paper_line", 0), 0)
    paths = sim.write_recording(rec, tmp_path)
    out = tmp_path / "track.csv"
    argv = ["--phone", str(paths["phone"]), "--uwb", str(paths["fixes"]), "--site", str(paths["site"])]
    assert bench_textbook.main([*argv, "-o", str(out)]) == 0
    poses = read_track(out)
    fused = [p for p in poses if p.source == "fused"]
    uwb = [p for p in poses if p.source == "uwb"]
    assert len(fused) == len(uwb) == len(rec.fixes)
    t = np.array([p.t_ns for p in fused])
    err = np.hypot(
        np.array([p.x for p in fused]) - np.interp(t, rec.truth.t_ns, rec.truth.x),
        np.array([p.y for p in fused]) - np.interp(t, rec.truth.t_ns, rec.truth.y),
    )
    # A smoother of the fixes: as good as they are (σ ~0.3 m), far from lost.
    assert float(np.mean(err[len(err) // 10 :])) < 0.6


def test_textbook_ekf_refuses_a_file_without_fixes(tmp_path, capsys):
    rec = sim.simulate(make_scenario("paper_line", 0), 0)
    paths = sim.write_recording(rec, tmp_path)
    empty = tmp_path / "empty.csv"
    empty.write_text("time_ns,tag,x,y\n", encoding="utf-8")
    rc = bench_textbook.main(
        ["--phone", str(paths["phone"]), "--uwb", str(empty), "-o", str(tmp_path / "t.csv")]
    )
    assert rc == bench_textbook.EXIT_USAGE
    assert "UWB fixes" in capsys.readouterr().err
