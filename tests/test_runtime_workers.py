"""Tracker worker processes: the same poses as trackers in the runtime thread; a dead worker is replaced."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np

from loggers.load import LOAD_SITE, SyntheticPhone
from server.runtime import Command, DrainTag, LocalTrackers, Result, WorkerTrackers, default_tracker_factory
from tracker.types import ImuChunk, Site, UwbFixes

T0 = 1_700_000_000_000_000_000
SECONDS = 12.0


def session_commands(person: str, index: int, seed_batches: int) -> list[list[Command]]:
    """A simulated walker as command lists: phone messages every 0.25 s, fixes every 0.1 s, drains
    after a seeded random number of messages (so batch boundaries differ from person to person)."""
    rng = np.random.default_rng(seed_batches)
    phone = SyntheticPhone(index, T0)
    batches: list[list[Command]] = [[(person, "new", Site.from_dict(LOAD_SITE))]]
    cur: list[Command] = []
    for k in range(1, int(SECONDS / 0.1) + 1):
        now = T0 + k * 100_000_000
        f = phone.fixes(now)
        cur.append((person, "fixes", UwbFixes(
            np.array([x["time_ns"] for x in f], np.int64), np.array([x["x"] for x in f]),
            np.array([x["y"] for x in f]), np.array([x["z"] for x in f]), np.array([x["quality"] for x in f], float),
        )))  # fmt: skip
        if k % 5 in (0, 3):  # ~0.25 s apart on average
            msg = phone.message(now)
            assert msg is not None
            rows: dict[str, list[tuple[int, float, float, float]]] = {}
            for r in msg["payload"]:
                v = r["values"]
                rows.setdefault(r["name"], []).append((r["time"], v["x"], v["y"], v["z"]))
            for name, rs in rows.items():
                t = np.array([r[0] for r in rs], np.int64)
                xyz = np.array([r[1:] for r in rs], float)
                cur.append((person, "imu", ImuChunk(name, t, xyz)))
        if rng.random() < 0.3:
            cur.append((person, "drain", DrainTag(now, "s", None, False)))
            batches.append(cur)
            cur = []
    cur.append((person, "drain", DrainTag(T0 + int(SECONDS * 1e9), "s", None, False)))
    batches.append(cur)
    return batches


def run_all(backend: LocalTrackers | WorkerTrackers, persons: list[str]) -> dict[str, list[Result]]:
    per = {p: session_commands(p, i, 7 + i) for i, p in enumerate(persons)}
    n_drains = sum(1 for b in per.values() for cmds in b for c in cmds if c[1] == "drain")
    got: dict[str, list[Result]] = {p: [] for p in persons}
    rounds = max(len(b) for b in per.values())
    received = 0
    for r in range(rounds):
        cmds: dict[int, list[Command]] = {}
        for p, b in per.items():
            if r < len(b):
                cmds.setdefault(backend.shard(p), []).extend(b[r])
        backend.send(cmds)
        for res in backend.poll():
            got[res[0]].append(res)
            received += 1
    deadline = time.monotonic() + 60
    while received < n_drains and time.monotonic() < deadline:
        for res in backend.poll(timeout=0.5):
            got[res[0]].append(res)
            received += 1
    assert received == n_drains
    return got


def poses(results: list[Result]) -> list[tuple[int, str, float, float, float]]:
    out = []
    for _, _, o, _, err in results:
        assert err is None
        assert o is not None
        out += [(x.t_ns, x.source, x.x, x.y, x.heading) for x in o.poses]
    return out


def test_worker_processes_give_the_same_poses_as_trackers_in_the_runtime_thread():
    persons = ["alice", "bob", "carol"]
    local = run_all(LocalTrackers(default_tracker_factory), persons)
    workers = WorkerTrackers(2)
    workers.start()
    try:
        assert {workers.shard(p) for p in persons} == {0, 1}  # both processes are used
        remote = run_all(workers, persons)
    finally:
        workers.close()
    for p in persons:
        a, b = poses(local[p]), poses(remote[p])
        assert len(a) > 50  # a real track: fixes at 10 Hz and steps for 12 s
        assert {s for _, s, *_ in a} >= {"fused", "uwb"}
        # bit-identical (NaN headings compare equal): same commands in the same order, only the process differs
        assert [(ti, s) for ti, s, *_ in a] == [(ti, s) for ti, s, *_ in b]
        np.testing.assert_array_equal(np.array([r[2:] for r in a]), np.array([r[2:] for r in b]))
        sa, sb = local[p][-1][3], remote[p][-1][3]
        assert sa is not None and sb is not None
        assert (sa.x, sa.y, sa.steps, sa.counters) == (sb.x, sb.y, sb.steps, sb.counters)
    assert all(not pr.is_alive() for pr in workers.procs)


def test_a_dead_worker_is_seen_and_replaced_and_its_replacement_tracks():
    workers = WorkerTrackers(1)
    workers.start()
    try:
        assert workers.dead() == []
        os.kill(workers.procs[0].pid, signal.SIGKILL)
        workers.procs[0].join(10)
        assert workers.dead() == [0]
        workers.restart(0)
        assert workers.dead() == []
        got = run_all(workers, ["dave"])
        assert len(poses(got["dave"])) > 50
    finally:
        workers.close()


def test_a_ctrl_c_for_the_whole_process_group_leaves_the_workers_to_the_server():
    workers = WorkerTrackers(1)
    workers.start()
    try:
        os.kill(workers.procs[0].pid, signal.SIGINT)  # what a terminal's Ctrl-C sends it too
        time.sleep(0.5)
        assert workers.dead() == []
        got = run_all(workers, ["erin"])
        assert len(poses(got["erin"])) > 50
    finally:
        workers.close()
    assert all(not pr.is_alive() for pr in workers.procs)


def big_result_commands(person: str, n_fixes: int) -> list[Command]:
    """A new tracker fed ``n_fixes`` UWB fixes at 10 Hz, then drained: a result of megabytes of poses,
    far more than a pipe holds, so the worker is still writing it while nobody reads."""
    t = T0 + np.arange(n_fixes, dtype=np.int64) * 100_000_000
    xy = np.full(n_fixes, 10.0)
    fixes = UwbFixes(t, xy, xy.copy(), np.ones(n_fixes), np.ones(n_fixes))
    return [(person, "new", Site.from_dict(LOAD_SITE)), (person, "fixes", fixes),
            (person, "drain", DrainTag(T0, "s", None, False))]  # fmt: skip


def poll_within(workers: WorkerTrackers, seconds: float) -> list[Result]:
    """``workers.poll()`` in a thread: fails (instead of hanging the test) if it does not return in time."""
    got: list[Result] = []
    th = threading.Thread(target=lambda: got.extend(workers.poll(timeout=0.2)), daemon=True)
    th.start()
    th.join(seconds)
    assert not th.is_alive(), "poll() is stuck reading a dead worker's half-written result"
    return got


def test_a_worker_killed_while_writing_a_result_wedges_neither_the_other_worker_nor_its_replacement():
    workers = WorkerTrackers(2)
    workers.start()
    try:
        victim = "erin"
        other = next(p for p in (f"p{i}" for i in range(100)) if workers.shard(p) != workers.shard(victim))
        i = workers.shard(victim)
        workers.send({i: big_result_commands(victim, 20000)})
        conn = workers.conns[i]
        assert conn is not None
        deadline = time.monotonic() + 60
        while not conn.poll(0.05):  # the first bytes of the result are in the pipe: it is being written
            assert time.monotonic() < deadline, "the worker never started writing its result"
        os.kill(workers.procs[i].pid, signal.SIGKILL)
        workers.procs[i].join(10)
        assert poll_within(workers, 10.0) == []  # the truncated result is dropped, not waited for
        assert workers.dead() == [i]
        workers.restart(i)
        assert workers.dead() == []
        got = run_all(workers, [victim, other])  # both workers: the replacement and the survivor
        assert len(poses(got[victim])) > 50 and len(poses(got[other])) > 50
    finally:
        workers.close()


def test_a_worker_killed_right_after_saying_ready_does_not_wedge_its_replacement():
    for _ in range(3):
        workers = WorkerTrackers(1)
        workers.start()
        try:
            os.kill(workers.procs[0].pid, signal.SIGKILL)
            workers.procs[0].join(10)
            assert poll_within(workers, 10.0) == []
            workers.restart(0)
            assert len(poses(run_all(workers, ["frank"])["frank"])) > 50
        finally:
            workers.close()
