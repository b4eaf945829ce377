"""The store's records: what its read API returns and its write API answers."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from server.batches import PhoneBatch
from tracker.types import ImuChunk, Site, UwbFixes, UwbRanges

#: The variant name of the tracks the live runtime writes.
LIVE = "live"
#: Kinds of output chunks.
POSES, STEPS, EVENTS = "poses", "steps", "events"
#: The event a logger-reported gap becomes (value: its length in s; PhoneBatch.gaps has the reason).
LOGGER_GAP = "logger_gap"


@dataclass
class Person:
    id: str
    name: str | None = None
    device_id: str | None = None
    tag_id: str | None = None
    auto: bool = False


@dataclass
class SessionInfo:
    """A phone recording: ``started_ns``/``ended_ns`` are the phone-clock span of its samples."""

    id: str
    device_id: str
    person_id: str | None
    frame: str | None
    started_ns: int | None
    ended_ns: int | None
    first_received_ns: int
    last_received_ns: int
    n_messages: int
    n_samples: int
    n_dropped: int
    tag_id: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class SessionInputs:
    """A stored session as tracker input (what ``run_tracker`` takes)."""

    session: SessionInfo
    chunks: list[ImuChunk]
    fixes: UwbFixes | None
    ranges: UwbRanges | None
    site: Site | None
    batches: list[PhoneBatch] = field(default_factory=list)
    clock_offset_ns: int = 0  # the live tracker's clock prior, UWB master minus phone


@dataclass
class IngestResult:
    """What storing one message did."""

    stored: bool
    person_id: str | None
    session_new: bool = False
    frame: str | None = None
