"""Figures of a ``humantrack load`` run: Prometheus histogram quantiles over the run only, the
server's CPU and RSS (psutil on its process tree), and the table the command prints."""

from __future__ import annotations

import math
import time
from typing import Any


def histogram_buckets(text: str, name: str, labels: str = "") -> dict[float, float]:
    """Cumulative bucket counts ``{le: count}`` of a Prometheus text-format histogram."""
    out: dict[float, float] = {}
    for line in text.splitlines():
        if not line.startswith(name + "_bucket{") or labels not in line:
            continue
        le = line.split('le="', 1)[1].split('"', 1)[0]
        k = math.inf if le == "+Inf" else float(le)
        out[k] = out.get(k, 0.0) + float(line.rsplit(" ", 1)[1])
    return out


def bucket_quantile(buckets: dict[float, float], q: float) -> float | None:
    """Quantile ``q`` of cumulative buckets (linear within a bucket), None if empty."""
    items = sorted(buckets.items())
    if not items or items[-1][1] <= 0:
        return None
    rank = q * items[-1][1]
    prev_le, prev_c = 0.0, 0.0
    for le, c in items:
        if c >= rank:
            if le == math.inf:
                return prev_le
            return prev_le + (le - prev_le) * ((rank - prev_c) / max(c - prev_c, 1e-12))
        prev_le, prev_c = le, c
    return prev_le


def delta_quantile(before: str, after: str, name: str, q: float, labels: str = "") -> float | None:
    """Quantile of what a histogram gained between two scrapes (the run, not the server's past).

    A quantile past the largest finite bucket comes back as that bucket's bound (a lower bound)."""
    b = histogram_buckets(before, name, labels)
    a = histogram_buckets(after, name, labels)
    return bucket_quantile({le: c - b.get(le, 0.0) for le, c in a.items()}, q)


def top_bucket(text: str, name: str) -> float | None:
    """The largest finite bucket bound of a histogram (quantiles at it mean "at least this")."""
    finite = [le for le in histogram_buckets(text, name) if le != math.inf]
    return max(finite) if finite else None


def _port_of(server: str) -> int:
    hostport = server.split("://", 1)[-1].split("/", 1)[0]
    return int(hostport.rpartition(":")[2] or 80)


def find_server_pid(server: str) -> int | None:
    """The pid listening on the server URL's port on this machine (None if not found or not ours)."""
    import psutil

    port = _port_of(server)
    try:
        conns = psutil.net_connections(kind="tcp")
    except (psutil.AccessDenied, OSError):
        return None
    for c in conns:
        if c.status == psutil.CONN_LISTEN and c.laddr and c.laddr.port == port and c.pid:
            return int(c.pid)
    return None


class ServerWatch:
    """CPU seconds and peak RSS of the server process and its children (psutil), sampled every
    ``period_s`` from a thread while the load runs."""

    def __init__(self, pid: int | None, period_s: float = 0.5) -> None:
        import psutil

        self._psutil = psutil
        self.proc = psutil.Process(pid) if pid else None
        self.period_s = period_s
        self.peak_rss = 0
        self._cpu: dict[int, float] = {}
        self._cpu0: dict[int, float] = {}
        self._stop = False
        self._thread: Any = None
        self._t0 = self._t1 = 0.0

    def _tree(self) -> list[Any]:
        if self.proc is None:
            return []
        try:
            return [self.proc, *self.proc.children(recursive=True)]
        except self._psutil.Error:
            return []

    def _sample(self) -> None:
        rss = 0
        for p in self._tree():
            try:
                ct = p.cpu_times()
                self._cpu[p.pid] = ct.user + ct.system
                rss += p.memory_info().rss
            except self._psutil.Error:
                continue
        self.peak_rss = max(self.peak_rss, rss)

    def start(self) -> None:
        import threading

        self._sample()
        self._cpu0 = dict(self._cpu)
        self._t0 = time.monotonic()

        def loop() -> None:
            while not self._stop:
                time.sleep(self.period_s)
                self._sample()

        self._thread = threading.Thread(target=loop, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop = True
        if self._thread is not None:
            self._thread.join()
        self._sample()
        self._t1 = time.monotonic()

    @property
    def cpu_s(self) -> float | None:
        if self.proc is None:
            return None
        return sum(c - self._cpu0.get(pid, 0.0) for pid, c in self._cpu.items())

    @property
    def main_cpu_s(self) -> float | None:
        """CPU seconds of the server process itself (the rest is its children: tracker workers)."""
        if self.proc is None:
            return None
        return self._cpu.get(self.proc.pid, 0.0) - self._cpu0.get(self.proc.pid, 0.0)

    @property
    def cpu_cores(self) -> float | None:
        """Mean cores busy between start and stop."""
        cpu = self.cpu_s
        return None if cpu is None or self._t1 <= self._t0 else round(cpu / (self._t1 - self._t0), 2)


#: The table ``humantrack load`` prints: (heading, figure key).
TABLE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("phones", "phones"),
    ("push s", "push_period_s"),
    ("ingest p50 ms", "ingest_p50_ms"),
    ("ingest p99 ms", "ingest_p99_ms"),
    ("sample→pose p50 ms", "sample_to_pose_p50_ms"),
    ("sample→pose p99 ms", "sample_to_pose_p99_ms"),
    ("server CPU cores", "server_cpu_cores"),
    ("server RSS MiB", "server_rss_peak_mib"),
    ("generator CPU cores", "generator_cpu_cores"),
    ("retried posts", "retries"),
    ("failed posts", "failed"),
    ("lost/dup samples", "samples_lost_or_duplicated"),
)


def table(figures: list[dict[str, Any]]) -> str:
    """Markdown table of runs (one row per run)."""
    head = "| " + " | ".join(h for h, _ in TABLE_COLUMNS) + " |"
    rule = "|" + "|".join("---:" for _ in TABLE_COLUMNS) + "|"

    def cell(f: dict[str, Any], k: str) -> str:
        v = f.get(k)
        if v is None:
            return "-"
        top = f.get("sample_to_pose_top_bucket_ms")
        if k.startswith("sample_to_pose_p") and top is not None and v >= top:
            return f"≥ {v:g}"  # past the histogram's largest bucket
        return str(v)

    rows = ["| " + " | ".join(cell(f, k) for _, k in TABLE_COLUMNS) + " |" for f in figures]
    return "\n".join([head, rule, *rows])


def histogram_quantile(text: str, name: str, q: float, labels: str = "") -> float | None:
    """Quantile ``q`` of a histogram in a Prometheus ``/metrics`` scrape (linear within a bucket; s for
    the latency histograms), or None if empty.

    labels: a substring the bucket lines must contain (e.g. ``route="sensorlogger"``).
    """
    buckets: list[tuple[float, float]] = []
    for line in text.splitlines():
        if not line.startswith(name + "_bucket{") or labels not in line:
            continue
        le = line.split('le="', 1)[1].split('"', 1)[0]
        buckets.append((float("inf") if le == "+Inf" else float(le), float(line.rsplit(" ", 1)[1])))
    if not buckets or buckets[-1][1] <= 0:
        return None
    buckets.sort()
    total = buckets[-1][1]
    rank = q * total
    prev_le, prev_c = 0.0, 0.0
    for le, c in buckets:
        if c >= rank:
            if le == float("inf"):
                return prev_le
            return prev_le + (le - prev_le) * ((rank - prev_c) / max(c - prev_c, 1e-12))
        prev_le, prev_c = le, c
    return prev_le
