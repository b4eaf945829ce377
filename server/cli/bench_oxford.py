"""Step counts on the whole Oxford step-counter dataset, read from its fetched repository.

``humantrack bench --oxford-repo GITDIR`` (or ``$HUMANTRACK_OXFORD_REPO``): the public repository
``github:Oxford-step-counter/DataSet`` (CC BY 4.0, credit: the Oxford Step Counter project),
brought here with the search tool's fetch, read with ``git show`` (or from a checkout of it); its
files are not copied into this repository. What it holds:

- ``optimisation/``: 48 traces (``optimisation/stats.csv``: three walkers, Nexus, Pixel and Samsung
  phones, seven placements from hand to trouser pocket and swinging arm, hard floor and carpet;
  duration and the ground-truth step count of each), ``accelerometer.csv`` each: time ns, sensor
  accuracy, x, y, z in m/s², gravity included, at 100–400 Hz;
- ``validation/``: 12 traces of two walkers in six placements, in the format that
  :func:`tracker.formats.oxford.read_oxford` reads (the six of user 1 are the bench's ``--oxford``
  files).

Each trace is tracked as ``humantrack track`` tracks a phone without gyroscope and the steps are
counted against the truth: other walkers, phones and placements than the development data, real
recordings all.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

from server.cli.bench_data import read_dataset_file
from tracker import accuracy
from tracker.formats.common import sorted_chunk
from tracker.types import ImuChunk

#: Environment variable naming the git directory (or checkout) of the Oxford dataset.
ENV_VAR = "HUMANTRACK_OXFORD_REPO"
#: The dataset's table of traces, and the folders of its two parts.
STATS = "optimisation/stats.csv"
OPTIMISATION = "optimisation/data"
VALIDATION = "validation"


def _validation_files(source: str) -> list[str]:
    """The validation CSV files' paths, sorted."""
    folder = Path(source) / VALIDATION
    if folder.is_dir():
        return sorted(f"{VALIDATION}/{p.name}" for p in folder.glob("*.csv"))
    r = subprocess.run(
        ["git", "--git-dir", source, "ls-tree", "--name-only", "HEAD", f"{VALIDATION}/"],
        capture_output=True,
        text=True,
        check=False,
    )
    return sorted(n for n in r.stdout.split() if n.endswith(".csv") and "~$" not in n)


def optimisation_chunk(raw: bytes) -> ImuChunk:
    """An optimisation trace's ``accelerometer.csv`` (time ns, accuracy, x, y, z) as samples of
    ``totalacceleration``, in time order (repeated times dropped)."""
    a = np.loadtxt(raw.decode("ascii").splitlines(), delimiter=",", ndmin=2)
    return sorted_chunk("totalacceleration", a[:, 0].astype(np.int64), a[:, 2:5])[0]


def _row(
    name: str, group: str, walker: str, phone: str, placement: str, truth: int, found: int
) -> dict[str, Any]:
    return {
        "trace": name,
        "part": group,
        "walker": walker,
        "phone": phone,
        "placement": placement,
        "truth": truth,
        "detected": found,
        "error": accuracy.step_count_error(found, truth),
    }


def oxford_dataset_figures(source: str | None) -> dict[str, Any]:
    """Steps found in every trace of the dataset at ``source`` against its truth, and the mean and
    worst |error|; {'missing': why} when no source is given or it holds no dataset."""
    from tracker.formats.oxford import read_oxford
    from tracker.person import run_tracker

    if not source:
        return {"missing": f"no Oxford step-counter repository given (--oxford-repo GITDIR or ${ENV_VAR})"}
    stats = read_dataset_file(source, STATS)
    if stats is None:
        return {
            "source": source,
            "missing": f"{source}: no {STATS} (not the Oxford-step-counter/DataSet repository)",
        }
    rows: list[dict[str, Any]] = []
    for line in stats.decode("utf-8").splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        d, walker, phone, placement, _surface, _duration, steps = (f.strip() for f in line.split(","))
        raw = read_dataset_file(source, f"{OPTIMISATION}/{d}/accelerometer.csv")
        if raw is None:
            continue
        out = run_tracker([optimisation_chunk(raw)])
        rows.append(_row(d, "optimisation", walker, phone, placement, int(steps), len(out.steps)))
    for path in _validation_files(source):
        raw = read_dataset_file(source, path)
        if raw is None:
            continue
        name = Path(path).name
        rec = read_oxford(Path(name), raw.decode("utf-8", errors="replace"))
        out = run_tracker(rec.chunks.values())
        walker, placement = (name.split("_") + ["", ""])[:2]
        rows.append(
            _row(name, "validation", walker, "", placement, int(rec.truth_steps or 0), len(out.steps))
        )
    rows = [r for r in rows if r["truth"] > 0]
    if not rows:
        return {"source": source, "missing": f"{source}: no traces with a step count"}
    errs = np.array([r["error"] for r in rows])
    worst = rows[int(np.argmax(np.abs(errs)))]
    return {
        "source": source,
        "traces": rows,
        "mean_abs_error": float(np.mean(np.abs(errs))),
        "median_abs_error": float(np.median(np.abs(errs))),
        "within_5pct": int(np.sum(np.abs(errs) <= 0.05)),
        "worst": {"trace": worst["trace"], "error": worst["error"]},
    }


def default_source(given: str | None) -> str | None:
    """The repository given on the command line, else ``$HUMANTRACK_OXFORD_REPO`` (None: neither)."""
    return given or os.environ.get(ENV_VAR) or None
