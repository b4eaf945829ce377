"""The columnar UWB parse (server.parse.uwb_batches_fast) gives the validating path's batches, and
hands every body it does not take to that path, which words the errors."""

from __future__ import annotations

import json
import math
import pickle

import numpy as np
import pytest

from server.errors import HumantrackError
from server.parse import UwbMessage, parse_uwb, uwb_batches, uwb_batches_fast, validate
from tracker.types import Anchor, Site, UwbFixes, UwbRanges

NOW = 1_750_000_000_000_000_000
SKEW_S = 86400.0
SITE = Site(anchors=(Anchor("A1", 0.0, 0.0, 2.0), Anchor("A2", 30.0, 0.0, 2.0), Anchor("A3", 0.0, 20.0, 2.0)))


class _Settings:
    max_clock_skew_s = SKEW_S
    uwb_site_margin_m = 5.0
    max_range_m = 200.0


def slow(raw: bytes, site: Site | None):
    msg = validate(UwbMessage, json.loads(raw))
    return uwb_batches(msg, NOW, SKEW_S, site, _Settings.uwb_site_margin_m, _Settings.max_range_m)


def fast(raw: bytes, site: Site | None):
    return uwb_batches_fast(raw, NOW, SKEW_S, site, _Settings.uwb_site_margin_m, _Settings.max_range_m)


def same(a, b) -> None:
    (ba, sa), (bb, sb) = a, b
    assert sa.dropped == sb.dropped
    assert [x.tag_id for x in ba] == [x.tag_id for x in bb]
    for x, y in zip(ba, bb, strict=True):
        assert (x.source, x.message_id, x.received_ns) == (y.source, y.message_id, y.received_ns)
        for kind in ("fixes", "ranges"):
            fx, fy = getattr(x, kind), getattr(y, kind)
            assert (fx is None) == (fy is None)
            if fx is not None:
                assert np.array_equal(fx.t_ns, fy.t_ns) and fx.t_ns.dtype == fy.t_ns.dtype
                for f in ("x", "y", "z", "quality", "range_m"):
                    if hasattr(fx, f):
                        np.testing.assert_array_equal(getattr(fx, f), getattr(fy, f))
                if kind == "ranges":
                    assert fx.anchor == fy.anchor
        assert x.pack() == y.pack()


def master_body(rng: np.random.Generator, n_tags: int, per_tag: int) -> dict:
    fixes = []
    for k in range(per_tag):
        for tag in range(n_tags):
            f = {"tag": tag if tag % 2 else f"tag-{tag}", "time_ns": NOW + k * 100_000_000 + tag,
                 "x": float(rng.uniform(-10, 40)), "y": float(rng.uniform(-10, 30))}  # fmt: skip
            if tag % 3 == 0:
                f["z"] = 1.1
            if tag % 4 == 0:
                f["quality"] = int(rng.integers(0, 100))
            fixes.append(f)
    ranges = [{"tag": "r1", "time_ns": NOW + k, "anchor": a, "range_m": float(rng.uniform(-5, 250))}
              for k in range(5) for a in ("A1", "A2", "A3", "A9")]  # fmt: skip
    return {"messageId": 17, "source": "m1", "fixes": fixes, "ranges": ranges}


@pytest.mark.parametrize("site", [None, SITE])
def test_a_well_formed_master_message_gives_the_validating_paths_batches_drops_and_stored_form(site) -> None:
    rng = np.random.default_rng(3)
    for n_tags, per_tag in ((1, 1), (7, 3), (40, 2)):
        raw = json.dumps(master_body(rng, n_tags, per_tag)).encode()
        got = fast(raw, site)
        assert got is not None
        same(got, slow(raw, site))
        same(pickle.loads(pickle.dumps(got)), got)  # as an ingest process hands them over
    if site is not None:
        assert got[1].dropped.get("outside_site", 0) > 0 and got[1].dropped.get("unknown_anchor", 0) > 0
    assert got[1].dropped.get("bad_range", 0) > 0


def test_ids_and_message_ids_are_stored_as_the_validating_path_stores_them() -> None:
    raw = json.dumps({"messageId": "abc", "fixes": [{"tag": 5, "time_ns": NOW, "x": 1, "y": 2}]}).encode()
    got = fast(raw, None)
    same(got, slow(raw, None))
    assert got[0][0].tag_id == "5" and got[0][0].message_id == "abc" and got[0][0].source == "master"
    assert got[0][0].fixes.x.dtype == np.float64 and math.isnan(got[0][0].fixes.z[0])


UNUSUAL = [
    (b'{"fixes": [{"tag": "a", "time_ns": %d, "x": NaN, "y": 1.0}, {"tag": "a", "time_ns": %d, "x": 2, "y": 1}]}', 1),
    (b'{"fixes": [{"tag": "a", "time_ns": %d, "x": null, "y": 1.0}, {"tag": "b", "time_ns": %d, "x": 2, "y": 1}]}', 1),
    (b'{"fixes": [{"tag": "a", "time_ns": %d, "x": "1", "y": 1.0}, {"tag": "b", "time_ns": %d, "x": 2, "y": 1}]}', 1),
    (b'{"fixes": [{"tag": "a", "time_ns": %d, "x": 1, "y": 1, "z": "up"}, {"tag": "a", "time_ns": %d, "x": 2, "y": 1}]}', 0),
    (b'{"ranges": [{"tag": "a", "time_ns": %d, "anchor": "A1", "range_m": null}, {"tag": "a", "time_ns": %d, "anchor": "A2", "range_m": 3}]}', 1),
]  # fmt: skip


@pytest.mark.parametrize(("template", "n_dropped"), UNUSUAL)
def test_a_body_with_a_value_that_is_not_a_number_goes_to_the_validating_path_which_drops_it(
    template: bytes, n_dropped: int
) -> None:
    raw = template % (NOW, NOW + 1)
    assert fast(raw, None) is None
    batches, stats = parse_uwb(raw, NOW, None, _Settings)
    assert stats.n_dropped == n_dropped
    assert sum(b.n_fixes + b.n_ranges for b in batches) == 2 - n_dropped


BAD = [
    (b"not json", "malformed JSON"),
    (b'{"fixes": []}', "at least one fix or range"),
    (b'{"fixes": [{"tag": "a", "time_ns": 5, "x": 1, "y": 1}]}', "fixes[0].time_ns"),
    (b'{"fixes": [{"tag": "a", "time_ns": %d, "x": 1, "y": 1}, {"tag": "a", "time_ns": %d, "x": 1, "y": 1}]}'
     % (NOW + 10, NOW), "fixes[1].time_ns"),
    (b'{"fixes": [{"tag": true, "time_ns": %d, "x": 1, "y": 1}]}' % NOW, "fixes[0].tag"),
    (b'{"fixes": [{"tag": "a", "time_ns": %d, "x": 1, "y": 1}], "messageId": false}' % NOW, "messageId"),
    (b'{"ranges": [{"tag": "a", "time_ns": %d, "range_m": 1}]}' % NOW, "anchor"),
]  # fmt: skip


@pytest.mark.parametrize(("raw", "words"), BAD)
def test_a_bad_body_is_refused_with_the_validating_paths_words(raw: bytes, words: str) -> None:
    assert fast(raw, None) is None
    with pytest.raises(HumantrackError) as e:
        parse_uwb(raw, NOW, None, _Settings)
    assert words in str(e.value)


def test_fixes_and_ranges_cross_a_process_bit_for_bit_small_or_large() -> None:
    rng = np.random.default_rng(5)
    for n in (0, 1, 2, 32, 33, 500):
        t = NOW + np.sort(rng.integers(0, 10**9, n))
        z = np.where(rng.random(n) < 0.3, np.nan, rng.normal(size=n))
        f = UwbFixes(t, rng.normal(size=n), rng.normal(size=n), z, rng.integers(0, 100, n))
        g = pickle.loads(pickle.dumps(f))
        for name in ("t_ns", "x", "y", "z", "quality"):
            a, b = getattr(f, name), getattr(g, name)
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
        r = UwbRanges(t, tuple(f"A{i % 4}" for i in range(n)), rng.uniform(0, 50, n))
        s = pickle.loads(pickle.dumps(r))
        assert s.anchor == r.anchor and s.t_ns.tobytes() == r.t_ns.tobytes() and s.t_ns.dtype == np.int64
        assert s.range_m.tobytes() == r.range_m.tobytes() and s.range_m.dtype == np.float64
