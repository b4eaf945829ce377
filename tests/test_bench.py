"""``humantrack bench``: a quick smoke run prints every table with finite figures, and its helpers are right.

The smoke run is one short scenario (paper_line, seed 0), one real Oxford file and the short
throughput walk. It checks the tables' rows and that the printed figures agree with the JSON; it does
not check the accuracy targets (those are benchmark figures, not tests).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from server.cli import bench, bench_scenarios, bench_settings, main
from tracker import accuracy

OXFORD_FILE = "user1_armband_1506423438471.csv"
NUMBER = r"[-+]?\d[\d,]*\.?\d*%?"
SCENARIO = "paper_line"


def _row(text: str, label: str, table: str = "") -> list[str]:
    """The cells after ``label`` on the first printed line that starts with it, after the title that
    starts with ``table`` (tables are space-aligned)."""
    lines = text.splitlines()
    if table:
        starts = [i for i, line in enumerate(lines) if line.strip().startswith(table)]
        assert starts, f"no table {table!r} in:\n{text}"
        lines = lines[starts[0] :]
    for line in lines:
        if line.strip().startswith(label + " ") or line.strip() == label:
            return line.strip()[len(label) :].split()
    raise AssertionError(f"no row {label!r} in:\n{text}")


def _num(cell: str) -> float:
    assert re.fullmatch(NUMBER, cell), f"not a number: {cell!r}"
    return float(cell.replace(",", "").rstrip("%"))


@pytest.fixture(scope="module")
def smoke(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, dict]:
    """Run ``humantrack bench --quick`` once on paper_line and one Oxford file; (stdout, JSON)."""
    src = bench_settings.DEFAULT_OXFORD_DIR / OXFORD_FILE
    if not src.exists():
        pytest.skip(f"Oxford data not found at {src}")
    tmp = tmp_path_factory.mktemp("bench")
    ox = tmp / "oxford"
    ox.mkdir()
    (ox / OXFORD_FILE).symlink_to(src)
    out_json = tmp / "bench.json"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["bench", "--quick", "--scenarios", SCENARIO, "--oxford", str(ox), "--json", str(out_json)])
    assert rc == 0
    return buf.getvalue(), json.loads(out_json.read_text(encoding="utf-8"))


def test_position_table_has_every_scoring_and_source_with_finite_figures(smoke: tuple[str, dict]) -> None:
    text, res = smoke
    for scoring in bench_settings.SCORINGS:
        for source in bench_settings.SOURCES:
            cells = _row(text, f"{SCENARIO} {scoring} {source}")
            n, mean, cov, lo, hi, p75, p95 = (_num(c) for c in cells)
            assert n > 0 and all(math.isfinite(v) for v in (mean, cov, lo, hi, p75, p95))
            assert 0 <= lo <= mean <= hi and p75 <= p95 <= hi and cov >= 0
            stats = res["scenarios"][SCENARIO]["position"][scoring][source]
            assert stats["n"] == n
            assert stats["mean"] == pytest.approx(mean, abs=1e-3)
            assert stats["p95"] == pytest.approx(p95, abs=1e-3)
    # the paper's path distance can never exceed the distance to the truth at the same time (per-step
    # poses all lie inside the truth's time span; a UWB fix may not, so it is left out here)
    pos = res["scenarios"][SCENARIO]["position"]
    for source in ("pdr", "fused"):
        assert pos["path"][source]["mean"] <= pos["time"][source]["mean"] + 1e-9
        assert pos["path"][source]["n"] == pos["time"][source]["n"]


def test_target_rows_report_the_fused_over_uwb_ratio(smoke: tuple[str, dict]) -> None:
    text, res = smoke
    ratio = _num(_row(text, f"{SCENARIO} fused/uwb mean (time)")[0])
    pos = res["scenarios"][SCENARIO]["position"]["time"]
    assert ratio == pytest.approx(pos["fused"]["mean"] / pos["uwb"]["mean"], abs=1e-3)
    cells = _row(text, f"{SCENARIO} fused_mean <= 0.75 x uwb_mean")
    assert cells[2] in ("yes", "NO") and cells[3] == "{}/1".format(int(cells[2] == "yes"))
    assert _row(text, f"{SCENARIO} fused_mean < pdr_mean")[2] in ("yes", "NO")


def test_activity_table_counts_every_truth_sample_once(smoke: tuple[str, dict]) -> None:
    text, res = smoke
    cells = _row(text, SCENARIO, table="Table I/II")
    tp, fp, tn, fn = (int(_num(c)) for c in cells[:4])
    figures = [_num(c) for c in cells[4:9]]
    assert all(0.0 <= f <= 100.0 for f in figures)
    assert figures[0] == pytest.approx(100.0 * (tp + tn) / (tp + fp + tn + fn), abs=0.05)
    a = res["scenarios"][SCENARIO]["activity"]
    assert (a["tp"], a["fp"], a["tn"], a["fn"]) == (tp, fp, tn, fn)
    # labelled samples: the truth's 100 Hz samples after the tracker's first activity decision
    duration = res["scenarios"][SCENARIO]["per_seed"][0]["duration_s"]
    assert 0.8 * duration * 100 < tp + fp + tn + fn <= duration * 100 + 1


def test_steps_and_beta_rows_are_filled(smoke: tuple[str, dict]) -> None:
    text, res = smoke
    cells = _row(text, f"{SCENARIO} 0")
    truth, detected = int(_num(cells[0])), int(_num(cells[1]))
    ps = res["scenarios"][SCENARIO]["per_seed"][0]
    assert (truth, detected) == (ps["steps"]["truth"], ps["steps"]["detected"])
    assert truth > 0 and detected > 0
    beta_hidden, beta_learned = _num(cells[3]), _num(cells[4])
    assert 0.2 < beta_hidden < 0.8 and beta_learned > 0
    matched, l_err, ratio = int(_num(cells[6])), _num(cells[7]), _num(cells[8])
    assert 0 < matched <= detected and 0 <= l_err < 1.0 and ratio > 0


def test_oxford_row_shows_ours_the_app_and_the_truth(smoke: tuple[str, dict]) -> None:
    text, res = smoke
    cells = _row(text, OXFORD_FILE)
    truth, app, detected = int(_num(cells[1])), int(_num(cells[2])), int(_num(cells[4]))
    # the file's own columns 5 and 6 (README: 335 true steps, the app counted 316)
    assert (truth, app) == (335, 316)
    assert detected == res["oxford"]["files"][0]["detected"] and detected > 0
    mean_row = _row(text, "mean |error|")
    assert _num(mean_row[0]) == pytest.approx(100 * abs(app - truth) / truth, abs=0.05)
    assert _num(mean_row[1]) == pytest.approx(100 * abs(detected - truth) / truth, abs=0.05)


def test_throughput_rows_count_every_imu_sample(smoke: tuple[str, dict]) -> None:
    text, res = smoke
    runs = res["throughput"]["runs"]
    assert [r["what"] for r in runs] == [
        "core, IMU only",
        "core, UWB fixes",
        "core, offline windows",
        "humantrack track (subprocess)",
        "textbook EKF (subprocess)",
    ]
    for r in runs:
        cells = _row(text, r["what"])
        assert int(_num(cells[0])) == r["samples"] > 0
        assert _num(cells[-1]) > 0 and _num(cells[-2]) > 0
    for r in runs[3:]:
        assert r["returncode"] == 0 and r["rows"] > 0, r.get("stderr")
    assert len({r["samples"] for r in runs}) == 1  # --quick: the commands run on the same walk
    assert runs[0]["uwb_fixes"] == 0 < runs[1]["uwb_fixes"] == runs[2]["uwb_fixes"] == runs[3]["uwb_fixes"]
    assert runs[4]["uwb_fixes"] == runs[1]["uwb_fixes"]
    assert runs[2]["steps"] == runs[1]["steps"]  # the offline windows find the same steps
    assert set(runs[0]["sensors"]) >= {"gyroscope"}
    assert res["throughput"]["walk"]["duration_s"] >= bench_settings.QUICK_THROUGHPUT_WALK_S
    ratio = _row(text, "track / textbook EKF")
    assert _num(ratio[0]) == pytest.approx(runs[3]["wall_s"] / runs[4]["wall_s"], abs=0.01)
    assert _num(ratio[1]) == pytest.approx(runs[3]["cpu_s"] / runs[4]["cpu_s"], abs=0.01)


def test_reference_polyline_thins_the_truth_and_keeps_its_ends() -> None:
    t = np.arange(0, 2000)
    x = np.concatenate([np.zeros(500), np.linspace(0.0, 15.0, 1500)])  # 5 s still, then 15 m
    truth = SimpleNamespace(x=x, y=np.zeros_like(x), t_ns=t)
    poly = bench_scenarios.reference_polyline(truth, spacing_m=0.5)  # type: ignore[arg-type]
    assert poly[0].tolist() == [0.0, 0.0] and poly[-1].tolist() == [15.0, 0.0]
    assert 30 <= len(poly) <= 32
    pts = np.array([[3.0, 0.3], [7.7, -1.2], [20.0, 0.0]])
    assert accuracy.path_errors(pts, poly, None, bench_settings.POLYLINE_BUDGET) == pytest.approx(
        [0.3, 1.2, 5.0]
    )


def test_match_steps_pairs_each_true_step_once_within_tolerance() -> None:
    det = np.array([100, 190, 205, 600], dtype=np.int64)
    true = np.array([0, 200, 400], dtype=np.int64)
    di, ti = bench_scenarios.match_steps(det, true, tol_ns=50)
    assert di.tolist() == [1] and ti.tolist() == [1]  # 205 is nearer but 190 comes first
    di, ti = bench_scenarios.match_steps(det, true, tol_ns=100)
    assert di.tolist() == [0, 1] and ti.tolist() == [0, 1]


def test_missing_oxford_folder_is_reported_not_raised(tmp_path: Path) -> None:
    res = bench_scenarios.oxford_figures(tmp_path / "absent")
    assert "missing" in res and "absent" in res["missing"]


def test_json_has_no_nan() -> None:
    obj = bench.jsonable({"a": float("nan"), "b": [np.float64(1.5), np.int64(2)], "c": (math.inf,)})
    assert json.dumps(obj, allow_nan=False) == '{"a": null, "b": [1.5, 2], "c": [null]}'
