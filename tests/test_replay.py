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

import httpx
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


def replay_run(server: Server, *args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    """``humantrack replay ... --json`` to ``server``, whatever its exit status."""
    cmd = [sys.executable, "-m", "server.cli", "replay", *args, "--server", server.url, "--token", TOKEN]
    return subprocess.run(cmd + ["--json", "--no-progress"], capture_output=True, text=True, timeout=timeout)


def recent_jsonl(folder: Path, device: str) -> tuple[Path, int]:
    """A Sensor Logger JSON Lines recording stamped a minute ago (replayed as recorded), and its sample count."""
    from loggers.replay import shift_chunks
    from tracker.formats import write_phone_jsonl

    rec = read_phone(FIX / "sensorlogger_push.jsonl")
    assert rec.t_start_ns is not None
    shifted = shift_chunks(rec.chunks, time.time_ns() - 60 * 10**9 - rec.t_start_ns)
    path = folder / "recent.jsonl"
    write_phone_jsonl(path, shifted, device, f"{device}-session")
    return path, rec.n_samples


def test_a_second_server_gets_the_whole_replay_and_a_rerun_with_nothing_to_send_says_why(
    shared: Server, server: Server, tmp_path: Path
) -> None:
    path, n_samples = recent_jsonl(tmp_path, "twice")
    spool = str(tmp_path / "spool.sqlite")  # one spool for both servers, as the default one would be
    runs = {}
    for name, srv in (("first", shared), ("second", server)):
        out = replay_run(srv, str(path), "--speed", "max", "--spool", spool, "--settle", "0")
        assert out.returncode == 0, out.stderr
        runs[name] = s = json.loads(out.stdout.strip().splitlines()[-1])
        assert s["sent"] == s["acknowledged"] == s["messages"] > 0 and s["resumed"] == 0
        (session,) = sessions_of(srv, "twice")
        assert session["n_samples"] == n_samples and session["id"] == "twice-session"
    again = replay_run(server, str(path), "--speed", "max", "--spool", spool, "--settle", "0")
    assert again.returncode == 3
    s = json.loads(again.stdout.strip().splitlines()[-1])
    assert s["sent"] == 0 and s["resumed"] == s["messages"] == runs["second"]["messages"]
    assert "nothing sent" in again.stderr and "already acknowledged" in again.stderr
    assert f"127.0.0.1:{server.port}" in again.stderr and "--session" in again.stderr


def test_a_replay_of_phone_and_uwb_files_pairs_them_into_one_fused_person(
    server: Server, tmp_path: Path
) -> None:
    """Issue 12.2: without --person the tag is paired with the phone, so the track is fused, not PDR only."""
    import csv
    import math

    sim = tmp_path / "sim"
    made = subprocess.run(
        [sys.executable, "-m", "server.cli", "simulate", "--scenario", "paper_line", "-o", str(sim)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert made.returncode == 0, made.stderr
    site = json.loads((sim / "site.json").read_text())
    auth = {"Authorization": f"Bearer {TOKEN}"}
    assert httpx.put(server.url + "/api/v1/site", json=site, headers=auth, timeout=10).status_code == 200
    s = replay_cli(
        server,
        str(sim / "phone.jsonl"),
        "--uwb",
        str(sim / "uwb_fixes.csv"),
        "--speed",
        "max",
        "--spool",
        str(tmp_path / "spool.sqlite"),
    )
    assert s["acknowledged"] == s["messages"] and s["uwb_messages"] > 0
    assert s["paired_tag"] == "tag1" and s["server_person"] == s["paired_person"]
    (person,) = [p for p in server.get("/api/v1/persons") if p["device_id"] == s["device_id"]]
    assert person["tag_id"] == "tag1" and not person["auto"]
    assert not [p for p in server.get("/api/v1/persons") if p["id"] != person["id"]]  # no tag-only person
    deadline = time.monotonic() + 30
    while (person["pose"] or {}).get("source") != "fused" and time.monotonic() < deadline:
        time.sleep(0.5)
        person = server.get(f"/api/v1/persons/{person['id']}")
    assert person["pose"]["source"] == "fused"
    with open(sim / "truth.csv") as f:
        *_, end = csv.DictReader(f)
    # The walk is 50 m long; unpaired (PDR only) the track ended 18 m off, fused it ends near the truth.
    miss = math.hypot(person["position"]["x"] - float(end["x"]), person["position"]["y"] - float(end["y"]))
    assert miss < 2.0, person
