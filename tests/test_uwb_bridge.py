"""The UWB master bridge: DWM1001 shell lines (garbled ones included), multilateration, posting.

The shell lines below follow the DWM1001 Firmware API guide's `lec`, `les` and `lep` output.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from loggers.phone_logger import Spool, Uploader, UploaderSettings
from loggers.uwb_bridge import (
    AnchorRange,
    Bridge,
    ShellParser,
    UwbPoster,
    format_lec,
    multilaterate_round,
    ranges_rounds,
)
from tracker.types import Anchor, Site, UwbRanges

LEC = (
    "DIST,4,AN0,1151,5.00,8.00,2.25,6.58,AN1,0CA8,0.00,8.00,2.25,6.38,"
    "AN2,111C,5.00,0.00,2.25,3.65,AN3,1150,0.00,0.00,2.25,3.94,POS,2.05,4.09,1.25,61"
)
LES = (
    "1151[5.00,8.00,2.25]=6.58 0CA8[0.00,8.00,2.25]=6.38 111C[5.00,0.00,2.25]=3.65 "
    "1150[0.00,0.00,2.25]=3.94 le_us=2540 est[2.05,4.09,1.25,61]"
)
LEP = "POS,2.05,4.09,1.25,61"

GARBLED = [
    "DIST,4,AN0,1151,5.00,8.00,2.25,6.58,AN1,0CA8,0.00,8.0",  # cut off mid-line
    "POS,2.05,4.09,1.25",  # missing quality
    "POS,2.05,4.09,1.25,61POS,2.06,4.10,1.25,60",  # two lines run together
    "DIST,4,AN0,1151,5.00,8.00,2.25,6.58,AN1,0CA8,0.00,8.00,2.25,6.38,AN2,111C,5.0#,0.00,2.25,3.65,"
    "AN3,1150,0.00,0.00,2.25,3.94,POS,2.05,4.09,1.25,61",  # a corrupted byte in a number
    "IST,4,AN0,1151,5.00,8.00,2.25,6.58",  # first byte lost
    "POS,2.05,4.09,1.25,161",  # quality above 100
    "DIST,3,AN0,1151,5.00,8.00,2.25,6.58,AN2,0CA8,0.00,8.00,2.25,6.38,AN1,111C,5.00,0.00,2.25,3.65",  # bad order
    "1151[5.00,8.00,2.25]=6.58 0CA8[0.00,8.0",  # les cut off
    "\x93\xff@@",  # noise
]


def test_lec_line_gives_four_ranges_and_the_master_position() -> None:
    rec = ShellParser().feed_line(LEC)
    assert rec is not None and rec.kind == "lec"
    assert [r.anchor for r in rec.ranges] == ["1151", "0CA8", "111C", "1150"]
    assert rec.ranges[0] == AnchorRange("1151", 5.0, 8.0, 2.25, 6.58)
    assert rec.pos == (2.05, 4.09, 1.25, 61.0)


def test_les_and_lep_lines_parse_to_the_same_round() -> None:
    p = ShellParser()
    les, lep, lec = p.feed_line(LES), p.feed_line(LEP), p.feed_line(LEC)
    assert les is not None and lep is not None and lec is not None
    assert les.ranges == lec.ranges and les.pos == lec.pos == lep.pos
    assert lep.ranges == ()


def test_garbled_and_partial_lines_are_counted_and_skipped() -> None:
    p = ShellParser()
    lines = ["dwm> lec", "", LEC] + GARBLED + [LEP, "dwm> "]
    good = [r for r in (p.feed_line(s) for s in lines) if r is not None]
    assert len(good) == 2
    assert p.counters.as_dict() == {"lines": len(lines), "parsed": 2, "garbled": len(GARBLED), "ignored": 3}
    assert len(p.counters.garbled_examples) == 5


def test_a_timestamp_prefix_is_used_as_the_line_time() -> None:
    p = ShellParser()
    a = p.feed_line(f"1700000000123456789 {LEP}")
    b = p.feed_line(f"1700000000.5,{LEC}")
    assert a is not None and a.t_ns == 1_700_000_000_123_456_789 and a.pos is not None
    assert b is not None and b.t_ns == 1_700_000_000_500_000_000 and len(b.ranges) == 4


def test_format_lec_round_trips_through_the_parser() -> None:
    rs = (AnchorRange("1A2B", 0.0, 0.0, 2.5, 3.21), AnchorRange("0C0D", 10.0, 0.0, 2.5, 7.89))
    rec = ShellParser().feed_line(format_lec(rs, (1.5, 2.5, 1.0, 77)))
    assert rec is not None and rec.ranges == rs and rec.pos == (1.5, 2.5, 1.0, 77.0)


def _square_ranges(x: float, y: float, z: float) -> tuple[AnchorRange, ...]:
    corners = [("A1", 0.0, 0.0), ("A2", 20.0, 0.0), ("A3", 20.0, 15.0), ("A4", 0.0, 15.0)]
    return tuple(
        AnchorRange(i, ax, ay, 2.5, math.sqrt((x - ax) ** 2 + (y - ay) ** 2 + (z - 2.5) ** 2))
        for i, ax, ay in corners
    )


def test_rounds_without_position_are_multilaterated_exactly() -> None:
    xyz = multilaterate_round(_square_ranges(7.3, 4.1, 1.0), tag_height_m=1.0)
    assert xyz is not None
    assert xyz[0] == pytest.approx(7.3, abs=1e-6) and xyz[1] == pytest.approx(4.1, abs=1e-6)
    assert xyz[3] == pytest.approx(100.0, abs=1e-3)
    assert multilaterate_round(_square_ranges(7.3, 4.1, 1.0)[:2], tag_height_m=1.0) is None


def test_ranges_are_grouped_into_rounds_by_time_and_anchor() -> None:
    site = Site(anchors=(Anchor("A1", 0, 0, 2.5), Anchor("A2", 20, 0, 2.5), Anchor("A3", 20, 15, 2.5)))
    t = np.array([0, 1, 2, 100_000_000, 100_000_001, 100_000_002, 100_000_003], dtype=np.int64) + 10**18
    rg = UwbRanges(t, ("A1", "A2", "A3", "A1", "A2", "A3", "A1"), np.arange(7.0))
    rounds = list(ranges_rounds(rg, site, window_ns=50_000_000))
    assert [(t0 - 10**18, [r.anchor for r in rs]) for t0, rs in rounds] == [
        (0, ["A1", "A2", "A3"]),
        (100_000_000, ["A1", "A2", "A3"]),
        (100_000_003, ["A1"]),
    ]


class _Recorder(httpx.BaseTransport):
    def __init__(self) -> None:
        self.bodies: list[dict[str, Any]] = []

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        self.bodies.append(json.loads(request.content))
        return httpx.Response(200, json={"ok": True})


def test_bridge_posts_master_fixes_multilaterated_fixes_and_ranges() -> None:
    rec = _Recorder()
    up = Uploader("http://bridge.test", "tok", Spool(None), UploaderSettings(), httpx.Client(transport=rec))
    poster = UwbPoster(up, bridge_id="b1", session_id="s1")
    bridge = Bridge(poster, "tag7", tag_height_m=1.0)
    t0 = 1_700_000_000_000_000_000
    bridge.feed_line(LEC, t0)
    bridge.feed_line(format_lec(_square_ranges(3.0, 9.0, 1.0), None), t0 + 100_000_000)  # no POS
    bridge.feed_line(GARBLED[0], t0 + 200_000_000)
    poster.flush()
    assert up.drain(5)
    assert len(rec.bodies) == 1
    body = rec.bodies[0]
    assert body["source"] == "b1" and body["messageId"] == "s1/0"
    # The second fix is multilaterated from ranges printed to the centimetre, as the shell does.
    assert [(f["time_ns"] - t0, round(f["x"], 1), round(f["y"], 1)) for f in body["fixes"]] == [
        (0, 2.0, 4.1),
        (100_000_000, 3.0, 9.0),
    ]
    assert body["fixes"][1]["x"] == pytest.approx(3.0, abs=0.01) and body["fixes"][1]["y"] == pytest.approx(
        9.0, abs=0.01
    )
    assert body["fixes"][0]["quality"] == 61.0
    assert len(body["ranges"]) == 8 and body["ranges"][0] == {
        "tag": "tag7",
        "time_ns": t0,
        "anchor": "1151",
        "range_m": 6.58,
    }
    assert bridge.counters.master_fixes == 1 and bridge.counters.multilaterated == 1
    assert bridge.parser.counters.garbled == 1


def test_bridge_command_streams_a_shell_log_to_the_real_server(tmp_path: Path) -> None:
    from served import TOKEN, Server

    t0 = time.time_ns()
    lines = ["dwm> lec"]
    for i in range(30):  # 3 s at 10 Hz, every 7th line garbled, every 5th without POS
        x, y = 2.0 + 0.1 * i, 5.0
        line = format_lec(_square_ranges(x, y, 1.0), None if i % 5 == 0 else (x, y, 1.0, 80))
        lines.append(f"{t0 + i * 100_000_000} " + (line[:37] if i % 7 == 3 else line))
    log = tmp_path / "shell.log"
    log.write_text("\n".join(lines) + "\n")
    server = Server(tmp_path)
    server.start()
    try:
        cmd = [
            sys.executable,
            "-m",
            "server.cli",
            "uwb-bridge",
            "--server",
            server.url,
            "--token",
            TOKEN,
            "--input",
            str(log),
            "--speed",
            "max",
            "--tag",
            "T9",
            "--tag-height",
            "1.0",
            "--spool",
            str(tmp_path / "spool.sqlite"),
        ]
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        assert "parsed 26 garbled 4 ignored 1" in out.stderr
        assert "fixes from master 21, multilaterated 5" in out.stderr and "pending 0" in out.stderr
        metrics = httpx.get(server.url + "/metrics").text
        assert 'humantrack_samples_total{kind="uwb_fix"} 26.0' in metrics
        assert 'humantrack_samples_total{kind="uwb_range"} 104.0' in metrics
        (tag,) = [p for p in server.get("/api/v1/persons") if p["tag_id"] == "T9"]  # auto-registered
        assert tag["auto"] is True
    finally:
        server.stop()
