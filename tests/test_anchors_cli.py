"""``humantrack anchors calibrate``: inter-anchor ranges CSV in, site JSON out, clear errors."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from server.cli import main
from tracker.types import Site

SITE = {
    "1": (0.0, 0.0),
    "2": (20.0, 0.0),
    "3": (30.0, 8.0),
    "4": (25.0, 16.0),
    "5": (5.0, 16.0),
    "6": (-3.0, 8.0),
}
Z = 2.5


def write_ranges(
    path: Path, noise: float = 0.0, header: bool = True, repeats: int = 1, seed: int = 0
) -> Path:
    rng = np.random.default_rng(seed)
    ids = list(SITE)
    lines = ["a,b,range_m"] if header else []
    lines.append("# measured with the anchors' own ranging")
    for i, a in enumerate(ids):
        for b in ids[i + 1 :]:
            d = float(np.hypot(*np.subtract(SITE[a], SITE[b])))
            for _ in range(repeats):
                lines.append(f"{a},{b},{d + (rng.normal(0, noise) if noise else 0.0):.4f}")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_calibrate_writes_the_site_in_the_paper_frame(tmp_path, capsys):
    ranges = write_ranges(tmp_path / "ranges.csv", noise=0.05, repeats=4)
    out = tmp_path / "site.json"
    rc = main(["anchors", "calibrate", str(ranges), "-o", str(out), "--z", "2.5", "--tag-height", "1.1"])
    assert rc == 0
    site = Site.from_dict(json.loads(out.read_text()))
    assert [a.id for a in site.anchors] == list(SITE)
    assert site.tag_height_m == 1.1
    for a in site.anchors:
        assert a.z == Z
        assert np.hypot(a.x - SITE[a.id][0], a.y - SITE[a.id][1]) < 0.08, a.id
    printed = capsys.readouterr().out
    assert "residual rms" in printed and "6 anchors from 15 pairs (60 ranges)" in printed
    rms = float(printed.split("residual rms ")[1].split()[0])
    assert 0.005 < rms < 0.05


def test_headerless_file_and_custom_order(tmp_path, capsys):
    ranges = write_ranges(tmp_path / "r.csv", header=False)
    out = tmp_path / "site.json"
    assert main(["anchors", "calibrate", str(ranges), "-o", str(out), "--order", "3,4"]) == 0
    d = json.loads(out.read_text())
    first, second = d["anchors"][0], d["anchors"][1]
    assert (first["id"], second["id"]) == ("3", "4")
    assert (first["x"], first["y"]) == (0.0, 0.0)
    assert second["y"] == pytest.approx(0.0, abs=1e-9) and second["x"] == pytest.approx(
        np.hypot(5, 8), abs=1e-3
    )  # 4-decimal CSV
    assert "residual rms 0.000 m" in capsys.readouterr().out


def test_per_anchor_heights(tmp_path):
    ranges = write_ranges(tmp_path / "r.csv")
    out = tmp_path / "site.json"
    # ranges were made without height differences, so equal heights keep them consistent
    z = ",".join(f"{k}=3.0" for k in SITE)
    assert main(["anchors", "calibrate", str(ranges), "-o", str(out), "--z", z]) == 0
    assert {a["z"] for a in json.loads(out.read_text())["anchors"]} == {3.0}


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        ("a,b,range_m\n1,2,5.0\n1,3,oops\n", ":3: expected range_m (column 3) to be a number"),
        ("1,2,5.0\n\n1,3\n", ":3: expected 'a,b,range_m'"),
        ("a,b,range_m\n1,2,5\n2,3,-4\n", ":3: expected range_m (column 3) to be a positive distance"),
        ("a,b,range_m\n# c\n1,2,5\n2,2,4\n", ":4: expected two different anchor ids"),
        ("1,2,5\n1,3,nan\n", ":2: expected range_m (column 3) to be a positive distance"),
        ("a,b,range_m\n", "found none"),
        ("1,2,5\n3,4,5\n", "separate groups"),
    ],
    ids=["not-a-number", "too-few-fields", "negative", "self-range", "nan", "empty", "disconnected"],
)
def test_malformed_input_is_explained_with_the_line_and_exit_2(tmp_path, capsys, body, expected):
    ranges = tmp_path / "bad.csv"
    ranges.write_text(body)
    out = tmp_path / "site.json"
    assert main(["anchors", "calibrate", str(ranges), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err
    assert str(ranges) in err
    assert not out.exists()


def test_missing_file_and_bad_options_exit_2(tmp_path, capsys):
    out = tmp_path / "site.json"
    assert main(["anchors", "calibrate", str(tmp_path / "nope.csv"), "-o", str(out)]) == 2
    assert "no such file" in capsys.readouterr().err
    ranges = write_ranges(tmp_path / "r.csv")
    assert main(["anchors", "calibrate", str(ranges), "-o", str(out), "--z", "high"]) == 2
    assert "--z: expected a height" in capsys.readouterr().err
    assert main(["anchors", "calibrate", str(ranges), "-o", str(out), "--z", "1=2.5"]) == 2
    assert "no height for anchors 2, 3, 4, 5, 6" in capsys.readouterr().err
    assert main(["anchors", "calibrate", str(ranges), "-o", str(out), "--order", "1,9"]) == 2
    assert "order names anchors with no range: 9" in capsys.readouterr().err
    assert not out.exists()


def test_the_installed_command_runs_end_to_end(tmp_path):
    exe = shutil.which("humantrack", path=str(Path(sys.executable).parent))
    cmd = [exe] if exe else [sys.executable, "-m", "server.cli"]
    ranges = write_ranges(tmp_path / "r.csv", noise=0.02, repeats=2)
    out = tmp_path / "site.json"
    done = subprocess.run(
        [*cmd, "anchors", "calibrate", str(ranges), "-o", str(out), "--z", "2.5"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    assert "residual rms" in done.stdout
    assert len(json.loads(out.read_text())["anchors"]) == 6
    bad = tmp_path / "bad.csv"
    bad.write_text("1,2,x\n")
    done = subprocess.run(
        [*cmd, "anchors", "calibrate", str(bad), "-o", str(out)], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 2 and "bad.csv:1:" in done.stderr and "Traceback" not in done.stderr
