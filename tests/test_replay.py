"""``humantrack replay`` against the real server (a uvicorn process on a free port, a real SQLite file).

Fixtures are tests/fixtures/ (written from DESIGN.md's format descriptions; the Oxford excerpt is
real data, CC BY 4.0, credited in tests/fixtures/README.md).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from served import TOKEN, Server

from loggers.replay import choose_offset, phone_outgoing, uwb_outgoing
from tracker.formats import read_phone, read_uwb

FIX = Path(__file__).parent / "fixtures"
OXFORD = FIX / "oxford_user1_hand_excerpt.csv"


@pytest.fixture(scope="module")
def shared(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """One server for the tests that only add sessions (each under its own device id)."""
    s = Server(tmp_path_factory.mktemp("server"))
    s.start()
    yield s
    s.stop()


def sessions_of(server: Server, device: str) -> list[dict[str, Any]]:
    return [x for x in server.get("/api/v1/sessions") if x["device_id"] == device]


def replay_cli(server: Server, *args: str, timeout: float = 120) -> dict[str, Any]:
    cmd = [
        sys.executable,
        "-m",
        "server.cli",
        "replay",
        *args,
        "--server",
        server.url,
        "--token",
        TOKEN,
        "--json",
        "--no-progress",
    ]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_oxford_replay_at_max_speed_reaches_the_server_and_yields_a_step_count(
    shared: Server, tmp_path: Path
) -> None:
    server = shared
    rec = read_phone(OXFORD)
    s = replay_cli(
        server,
        str(OXFORD),
        "--speed",
        "max",
        "--person",
        "oxford-hand",
        "--spool",
        str(tmp_path / "spool.sqlite"),
    )
    assert s["messages"] == s["queued"] == s["acknowledged"] > 0
    assert s["retried"] == 0 and s["rejected"] == 0 and s["pending"] == 0
    assert s["samples"] == rec.n_samples
    assert rec.truth_steps == 33
    assert s["server_steps"] is not None and abs(s["server_steps"] - rec.truth_steps) <= 4
    (session,) = sessions_of(server, "oxford-hand")
    assert session["n_samples"] == rec.n_samples and session["n_messages"] == s["messages"]


@pytest.mark.parametrize(
    "name", ["sensorlogger_push.jsonl", "sensorlogger_export", "sensorlogger_export.zip", "getsensordata.txt"]
)
def test_every_phone_format_replays_to_the_server_sample_for_sample(
    shared: Server, tmp_path: Path, name: str
) -> None:
    rec = read_phone(FIX / name)
    device = "fmt-" + name.replace(".", "-")
    s = replay_cli(
        shared,
        str(FIX / name),
        "--speed",
        "max",
        "--spool",
        str(tmp_path / "spool.sqlite"),
        "--settle",
        "0",
        "--person",
        device,
    )
    assert s["acknowledged"] == s["messages"] > 0 and s["rejected"] == 0
    assert s["samples"] == rec.n_samples
    assert [x["n_samples"] for x in sessions_of(shared, device)] == [rec.n_samples]


def test_uwb_file_is_replayed_alongside_on_the_same_shifted_timeline() -> None:
    rec = read_phone(FIX / "sensorlogger_push.jsonl")
    uwb = read_uwb(FIX / "uwb_fixes.csv")
    now = 1_800_000_000_000_000_000
    off = choose_offset(rec, "auto", now)
    assert off == now - rec.t_start_ns  # the fixture is from 2023: shifted to now
    phone = list(phone_outgoing(rec, "p", "s", off, 0.25, raw=False))
    ub = list(uwb_outgoing(uwb, None, "s", off, 0.25))
    assert phone[0].t_ns >= now and ub
    first_fix = min(int(f.t_ns[0]) for f in uwb.fixes.values())
    posted = [f["time_ns"] for o in ub for f in o.body["fixes"]]  # type: ignore[index]
    assert posted[0] == first_fix + off
    assert len(posted) == sum(len(f) for f in uwb.fixes.values())


@pytest.mark.slow
def test_killed_replay_and_killed_server_resume_with_every_message_stored_once(
    server: Server, tmp_path: Path
) -> None:
    rec = read_phone(OXFORD)
    spool = str(tmp_path / "spool.sqlite")
    cmd = [
        sys.executable,
        "-m",
        "server.cli",
        "replay",
        str(OXFORD),
        "--server",
        server.url,
        "--token",
        TOKEN,
        "--speed",
        "8",
        "--person",
        "killed",
        "--spool",
        spool,
        "--no-progress",
        "--json",
        "--timeout",
        "1",
        "--drain-timeout",
        "60",
        "--settle",
        "0",
    ]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    deadline = time.monotonic() + 30
    while not any(x["n_messages"] >= 10 for x in sessions_of(server, "killed")):  # well under way
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.1)
    server.kill()  # outage: the server dies mid-stream
    time.sleep(0.5)
    proc.send_signal(signal.SIGKILL)  # and so does the logger
    proc.wait(10)
    server.start()
    first = sessions_of(server, "killed")
    assert first and first[0]["n_messages"] < 60  # something was left to resend
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 0, out.stderr
    s = json.loads(out.stdout.strip().splitlines()[-1])
    assert s["pending"] == 0 and s["resumed"] > 0
    (session,) = sessions_of(server, "killed")
    assert session["id"] == s["session_id"] == first[0]["id"]
    assert session["n_messages"] == s["messages"]
    assert session["n_samples"] == rec.n_samples  # every sample, none twice
