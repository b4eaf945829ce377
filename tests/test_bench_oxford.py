"""The whole Oxford step-counter dataset in the bench (server/cli/bench_oxford.py), on a small
dataset of the same layout made here: a checkout and a git directory."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from helpers import walk_signal

from server.cli.bench_oxford import ENV_VAR, default_source, optimisation_chunk, oxford_dataset_figures

STEPS_PER_S = 1.8
SECONDS = 30.0


def _dataset(root: Path) -> Path:
    """optimisation/stats.csv and one trace (a phone lying flat in a walker's hand: gravity on z,
    the walk's vertical acceleration on it), with the layout of github:Oxford-step-counter/DataSet."""
    t, a = walk_signal(rate=100.0, freq=STEPS_PER_S, seconds=SECONDS)
    t = t + 1_000_000_000
    d = root / "optimisation" / "data" / "Test_Walker_Hard_InHand_1"
    d.mkdir(parents=True)
    rows = [
        f"{ti},3,{0.05:.4f},{-0.02:.4f},{9.81 + ai:.5f}"
        for ti, ai in zip(t.tolist(), a.tolist(), strict=True)
    ]
    (d / "accelerometer.csv").write_text("\n".join(rows) + "\n", encoding="ascii")
    truth = int(SECONDS * STEPS_PER_S)
    (root / "optimisation" / "stats.csv").write_text(
        "#dir, user, phone, position, surface, duration(s), steps \n"
        f"Test_Walker_Hard_InHand_1, Walker, Test, InHand, Hard, {SECONDS:.0f}, {truth}\n"
        # listed but absent, as the dataset's patients' traces are
        "Absent_Walker_Hard_InHand_1, Walker, Test, InHand, Hard, 30, 50\n",
        encoding="utf-8",
    )
    return root


def test_a_checkout_of_the_dataset_is_counted(tmp_path: Path) -> None:
    fig = oxford_dataset_figures(str(_dataset(tmp_path / "DataSet")))
    assert "missing" not in fig
    (row,) = fig["traces"]  # the absent trace is left out
    assert (row["walker"], row["phone"], row["placement"]) == ("Walker", "Test", "InHand")
    assert row["truth"] == 54
    assert abs(row["error"]) <= 0.1
    assert fig["mean_abs_error"] == pytest.approx(abs(row["error"]))
    assert fig["worst"]["trace"] == "Test_Walker_Hard_InHand_1"


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git")
def test_its_git_directory_is_read_as_fetch_leaves_it(tmp_path: Path) -> None:
    work = _dataset(tmp_path / "work")
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t", "-C", str(work)]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "."], check=True)
    subprocess.run([*git, "commit", "-q", "-m", "data"], check=True)
    bare = tmp_path / "repo"
    subprocess.run(["git", "clone", "-q", "--bare", str(work), str(bare)], check=True)
    from_git = oxford_dataset_figures(str(bare))
    from_checkout = oxford_dataset_figures(str(work))
    assert from_git["traces"] == from_checkout["traces"]


def test_no_dataset_says_why(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ENV_VAR, raising=False)
    assert default_source(None) is None
    assert "--oxford-repo" in oxford_dataset_figures(None)["missing"]
    assert "stats.csv" in oxford_dataset_figures(str(tmp_path))["missing"]
    monkeypatch.setenv(ENV_VAR, str(tmp_path))
    assert default_source(None) == str(tmp_path)
    assert default_source("x") == "x"


def test_a_trace_is_read_in_time_order() -> None:
    raw = b"300,3,0,0,9.8\n100,3,1,0,9.8\n200,3,2,0,9.8\n200,3,9,9,9.8\n"
    c = optimisation_chunk(raw)
    assert c.sensor == "totalacceleration"
    assert c.t_ns.tolist() == [100, 200, 300]
    assert c.xyz[:, 0].tolist() == [1.0, 2.0, 0.0]
    assert np.all(np.isfinite(c.xyz))
