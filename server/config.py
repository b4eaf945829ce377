"""Server settings: one frozen pydantic model, read from ``HUMANTRACK_*`` environment variables and
command-line arguments (arguments win).

Every threshold the server applies to incoming data is a named, documented field here.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator

#: Environment variable prefix: ``HUMANTRACK_DB``, ``HUMANTRACK_PORT``, ``HUMANTRACK_TOKEN`` ...
ENV_PREFIX = "HUMANTRACK_"

#: File (in the data folder) holding the generated write token when none is configured.
TOKEN_FILE = "token"
#: File (in the data folder) holding the generated read token.
READ_TOKEN_FILE = "read_token"
#: Length in bytes of generated tokens (before URL-safe base64).
TOKEN_BYTES = 24


class Settings(BaseModel):
    """Everything ``humantrack serve`` can be told. Immutable once built."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    db: Path = Field(Path("data/humantrack.db"), description="SQLite file (its folder is the data folder)")
    host: str = Field("127.0.0.1", description="address to listen on")
    port: int = Field(8000, description="HTTP port")
    map_port: int = Field(
        8080,
        description="internal port of the live map (viser, bound to 127.0.0.1; served at /map/ behind the"
        " read token); 0 disables the map",
    )
    site: Path | None = Field(
        None, description="site JSON loaded at start (stored, replaces the stored site)"
    )
    token: str | None = Field(None, description="write token (ingest and configuration); read is allowed too")
    read_token: str | None = Field(None, description="read-only token (API, reports, stream)")
    auth: bool = Field(True, description="require tokens; False only for local experiments and tests")
    auto_register: bool = Field(True, description="register unknown phones and tags on first data")
    ssl_certfile: Path | None = None
    ssl_keyfile: Path | None = None

    # ---- ingest checks
    max_body_bytes: int = Field(4 * 1024 * 1024, description="request bodies larger than this get 413")
    max_clock_skew_s: float = Field(86400.0, description="reject data stamped further than this from now")
    uwb_site_margin_m: float = Field(
        10.0, description="UWB fixes further than this outside the site: rejected"
    )
    max_range_m: float = Field(500.0, description="UWB ranges above this (or negative) are dropped")

    # ---- back-pressure and ingest processes (issue 10)
    ingest_queue_max: int = Field(
        20000,
        description="store writes waiting past which ingest answers 503 + Retry-After (bounds memory: ~10 KB each)",
    )
    runtime_inbox_max: int = Field(
        20000,
        description="messages waiting for the runtime thread past which ingest answers 503 + Retry-After",
    )
    retry_after_s: int = Field(1, ge=1, description="Retry-After (s) of a back-pressure 503")
    ingest_workers: int = Field(
        0, ge=0, description="HTTP ingest processes on ingest_port (0: ingest only in the main process)"
    )
    ingest_port: int = Field(
        0, ge=0, description="port the ingest processes share (SO_REUSEPORT); 0: port + 1"
    )
    ingest_inflight_max: int = Field(
        2000, description="requests one ingest process has forwarded and not had answered: past it, 503"
    )

    # ---- store
    sqlite_synchronous: str = Field("FULL", description="PRAGMA synchronous: FULL (power-safe) or NORMAL")
    write_batch_max: int = Field(512, description="most requests committed in one transaction (group commit)")

    # ---- runtime
    reorder_window_s: float = Field(0.1, description="hold data this long to feed each tracker in time order")
    runtime_tick_s: float = Field(0.01, description="runtime worker wake-up period")
    runtime_uwb_drain_s: float = Field(
        0.25,
        ge=0,
        description="a person fed UWB data alone is drained (its tracker run, its output collected) at most "
        "this often (s); phone data is drained at once. Fixes come 10 times a second per tag and, until "
        "the phone's next message, the tracker can take few of them: a drain each would be wasted work",
    )
    clock_window: int = Field(200, description="messages over which a source's clock offset is estimated")
    clock_prior_min_s: float = Field(
        30.0,
        ge=0,
        description="the receive-time estimate of UWB master minus phone clock is given to trackers only "
        "from this size on (s): a clock not synchronised at all (a master counting from its boot, a time "
        "zone). Phones and masters on NTP agree within a second; an offset of seconds from receive times "
        "is a delivery delay (a fast replay, a spool), which must not change the track",
    )
    late_source_s: float = Field(
        2.0,
        gt=0,
        description="a source whose data arrives this much (s) behind the person's other source is late "
        "(a spool after a Wi-Fi outage): once it has caught up, the session is re-tracked from the store",
    )
    runtime_busy_drain_s: float = Field(
        0.25,
        ge=0,
        description="while the tracker workers are behind (more drains outstanding than persons), each person "
        "is drained at most this often (s), phone data too: bigger batches cost the tracker less per sample "
        "(1 s of data per drain ~1.8 ms of CPU per walk-second, 0.25 s ~3.5 ms). Not more: near saturation "
        "(300 phones) the workers often count as behind, and 1 s put sample-to-pose p99 at 650-690 ms, 0.25 s at 242 ms",
    )
    tracker_backlog: float = Field(
        4.0,
        gt=0,
        description="drains outstanding per person past which the runtime takes no new messages (its inbox "
        "fills and ingest answers 503): the tracker workers' queues stay bounded",
    )
    tracker_backlog_min: int = Field(200, ge=1, description="... and at least this many")
    retrack_busy_inbox: int = Field(
        1000,
        ge=0,
        description="re-tracks wait while more messages than this wait for the runtime: an overloaded server "
        "delivers late (503 and retries), and re-reading and re-feeding sessions then would only deepen it",
    )
    retracks_per_s: float = Field(
        2.0,
        gt=0,
        description="at most this many sessions re-tracked a second (a master's late post is late for every tag)",
    )
    session_margin_s: float = Field(
        5.0, description="UWB data this far outside a session's span belongs to it"
    )
    replay_max_s: float = Field(
        6 * 3600.0,
        description="on restart, a person's latest session is rebuilt if it had data this recently",
    )
    rebuild_window_s: float = Field(
        120.0,
        ge=0,
        description="on restart, each tracker is rebuilt from this much of its person's newest data (s of "
        "data before the newest stored message; 0: the whole latest session). Replaying costs what tracking "
        "did: a whole shift of hundreds of persons would keep the live map blind, and ingest answering 503, "
        "for tens of minutes; two minutes of data place the walker and learn the fixes' noise and the heading "
        "again, and the report re-tracks the whole session as before",
    )
    retrack_window_s: float = Field(
        120.0,
        ge=0,
        description="a re-track after late data starts this much (s of data) before the late data's oldest "
        "time, with a fresh tracker, and replaces the stored live track from that time on only (0: the whole "
        "session is re-tracked). Re-tracking a whole shift costs what tracking it did (four hours of a person "
        "~30 s of a tracker worker, while its other persons wait); two minutes place the walker and learn "
        "the fixes' noise and the heading again, as for a restart (rebuild_window_s)",
    )
    retrack_piece_s: float = Field(
        5.0,
        gt=0,
        description="a re-track feeds its stored data to the fresh tracker this much (s of data) at a time, and "
        "the next piece only once the last one's output is back: the tracker worker runs the other persons' "
        "live drains in between (120 s fed at once kept them waiting ~0.65 s: with 29 Wi-Fi outages among "
        "100 phones sample-to-pose p99 688 ms, 181 ms a piece at a time). The track is the same for any piece "
        "size (tracker.feeding.feed_windows)",
    )
    track_flush_s: float = Field(0.5, description="how often live tracks are written to the store")
    tracker_workers: int = Field(
        1,
        ge=0,
        description="tracker processes (persons sharded over them); 0: trackers in the runtime thread",
    )
    gc_thresholds: tuple[int, int, int] = Field(
        (100_000, 50, 100),
        description="the server process's garbage-collector thresholds (gc.set_threshold, Python's default "
        "700, 10, 10): ingest makes many short-lived objects, and with the default the collector's passes over "
        "a server's heap took a third of the main process at 300 phones (ingest p99 1.4 s against 0.4 s)",
    )
    tracker_nice: int = Field(
        5,
        ge=0,
        le=19,
        description="niceness added to the tracker processes: when the cores are saturated, ingest (the "
        "acknowledgement that data is stored) runs first and tracking falls behind, not the other way round",
    )
    ws_queue_max: int = Field(
        10000, description="per-subscriber WebSocket queue; older poses dropped past it"
    )

    # ---- safety (issue 11)
    webhooks: tuple[str, ...] = Field(
        (), description="URLs every fence and proximity event is POSTed to (also settable per site)"
    )

    @field_validator("webhooks", mode="before")
    @classmethod
    def _split_webhooks(cls, v: Any) -> Any:
        """``HUMANTRACK_WEBHOOKS`` holds the URLs comma-separated."""
        return tuple(u.strip() for u in v.split(",") if u.strip()) if isinstance(v, str) else v

    @property
    def ingest_port_used(self) -> int:
        """The port of the ingest processes: ``ingest_port``, or ``port + 1`` when that is 0."""
        return self.ingest_port or self.port + 1

    @property
    def data_dir(self) -> Path:
        """The folder of the SQLite file: generated tokens live here too."""
        return self.db.parent

    @classmethod
    def from_env(cls, environ: dict[str, str] | None = None, **overrides: Any) -> Settings:
        """Build from ``HUMANTRACK_<FIELD>`` variables, then ``overrides`` (None values ignored)."""
        env = os.environ if environ is None else environ
        values: dict[str, Any] = {}
        for name, field in cls.model_fields.items():
            raw = env.get(ENV_PREFIX + name.upper())
            if raw is None:
                continue
            if field.annotation is bool:
                values[name] = raw.strip().lower() in ("1", "true", "yes", "on")
            else:
                values[name] = raw
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls.model_validate(values)

    def with_tokens(self, announce: bool = True) -> Settings:
        """Fill in missing tokens from the data folder, generating and storing them on first start.

        announce: print generated/loaded tokens so the operator can paste them into the phones.
        """
        if not self.auth:
            return self
        updates: dict[str, str] = {}
        for field, fname, label in (("token", TOKEN_FILE, "write"), ("read_token", READ_TOKEN_FILE, "read")):
            if getattr(self, field):
                continue
            path = self.data_dir / fname
            if path.exists():
                updates[field] = path.read_text().strip()
                state = "loaded from"
            else:
                path.parent.mkdir(parents=True, exist_ok=True)
                tok = secrets.token_urlsafe(TOKEN_BYTES)
                path.write_text(tok + "\n")
                path.chmod(0o600)
                updates[field] = tok
                state = "generated into"
            if announce:
                print(f"humantrack: {label} token ({state} {path}): {updates[field]}")
        return self.model_copy(update=updates)
