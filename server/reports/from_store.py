"""Read a stored session into a :class:`ReportInput`; re-process stored raw data as a new variant.

This is the only part of the reports that knows the store (:mod:`server.store`). It uses:
``session``, ``session_inputs`` (raw data as tracker input), ``session_output`` and ``variants``
(tracks and events by variant), ``put_variant`` and ``put_reference`` / ``reference``.

Besides tracks, a report wants each variant's settings overrides, tracker counters and final
magnetometer calibration. The store keeps tracker *outputs* only, so these are saved as a small JSON
document beside the session's references, under the name ``variant-meta:<variant>``
(:data:`VARIANT_META_PREFIX`). Where none is stored (the live variant), they are recovered by running
the stored raw data through the tracker once more with default settings: deterministic, and the raw
data is only read.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.errors import NotFound
from server.reports.model import (
    SOURCES,
    ActivityLabels,
    DataQualityInput,
    Reference,
    ReportInput,
    SafetyInput,
    SessionMeta,
    VariantData,
)
from tracker.safety import event_from_omlox, fences_from_site_zones
from tracker.safety.geometry import FenceError
from tracker.settings import TrackerSettings
from tracker.smoother import SMOOTHED
from tracker.types import TrackerOutput
from tracker.units import NS_PER_S as NS

#: Reference name under which the session's ground truth is stored.
REFERENCE_NAME = "reference"
#: Reference name under which the session's activity labels are stored.
LABELS_NAME = "activity-labels"
#: Prefix of the per-variant metadata documents (settings, counters, magcal state).
VARIANT_META_PREFIX = "variant-meta:"
#: The runtime's own variant (server.store.LIVE).
LIVE = "live"
#: Most safety events one report reads (a bound on the page's tables; a shift has a few hundred).
REPORT_MAX_EVENTS = 100_000
#: Allowed variant names: short, URL- and file-safe.
VARIANT_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


class SettingsError(ValueError):
    """An override names an unknown TrackerSettings field or gives it a value of the wrong type."""

    def __init__(self, detail: str, field: str) -> None:
        super().__init__(detail)
        self.field = field


def _coerce(name: str, default: Any, value: Any) -> Any:
    """``value`` checked against the type of the default; nested settings dataclasses from dicts."""
    if dataclasses.is_dataclass(default) and not isinstance(default, type):
        if not isinstance(value, Mapping):
            raise SettingsError(f"{name}: expected an object of {type(default).__name__} fields", name)
        return _replace(default, value, prefix=f"{name}.")
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise SettingsError(f"{name}: expected true or false", name)
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise SettingsError(f"{name}: expected an integer", name)
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
            raise SettingsError(f"{name}: expected a finite number", name)
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise SettingsError(f"{name}: expected a string", name)
        return value
    if isinstance(default, tuple) and isinstance(value, list):
        return tuple(value)
    if type(value) is not type(default):
        raise SettingsError(f"{name}: expected {type(default).__name__}", name)
    return value


def _replace(base: Any, overrides: Mapping[str, Any], prefix: str = "") -> Any:
    known = {f.name for f in dataclasses.fields(base)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        names = ", ".join(prefix + u for u in unknown)
        raise SettingsError(f"unknown tracker setting(s): {names}", prefix + unknown[0])
    changes = {k: _coerce(prefix + k, getattr(base, k), v) for k, v in overrides.items()}
    return dataclasses.replace(base, **changes)


def settings_schema(base: Any = None) -> dict[str, Any]:
    """JSON schema of the overrides :func:`settings_with` takes: every TrackerSettings field with the
    type :func:`_coerce` checks, nested settings as objects, no other name."""
    base = TrackerSettings() if base is None else base
    props: dict[str, Any] = {}
    for f in dataclasses.fields(base):
        v = getattr(base, f.name)
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            props[f.name] = settings_schema(v)
            continue
        if isinstance(v, bool):
            props[f.name] = {"type": "boolean"}
        elif isinstance(v, int):
            props[f.name] = {"type": "integer"}
        elif isinstance(v, float):
            props[f.name] = {"type": "number"}
        elif isinstance(v, str):
            props[f.name] = {"type": "string"}
        elif isinstance(v, tuple):
            props[f.name] = {"type": "array"}
        else:
            props[f.name] = {}
        props[f.name]["description"] = f"default {v!r}"
    return {"type": "object", "properties": props, "additionalProperties": False}


def settings_with(overrides: Mapping[str, Any]) -> TrackerSettings:
    """``dataclasses.replace(TrackerSettings(), **overrides)`` with every name and type checked.

    Nested settings (``magcal``) take an object of their own fields. Raises :class:`SettingsError`.
    """
    return _replace(TrackerSettings(), overrides)


class TrackerRunError(ValueError):
    """The tracker raised while re-processing with the requested settings."""


@dataclass
class Processed:
    """One run of the tracker over a session's stored raw data."""

    output: TrackerOutput
    counters: dict[str, int]
    magcal_state: dict[str, Any] | None


def process_inputs(inputs: Any, settings: TrackerSettings, smooth: bool = False) -> Processed:
    """Run stored raw data (``server.store.SessionInputs``) through a fresh PersonTracker, offline,
    exactly as :func:`tracker.person.run_tracker` does, with the clock prior the live tracker had
    (``inputs.clock_offset_ns``), keeping the tracker to read its counters and magnetometer
    calibration (run_tracker returns the output only). smooth: the fused poses smoothed as well
    (source ``smoothed``, :mod:`tracker.smoother`)."""
    from tracker.feeding import feed_offline
    from tracker.person import PersonTracker

    off = int(inputs.clock_offset_ns)
    tr = PersonTracker(settings, inputs.site, off, smooth=smooth)
    out = feed_offline(tr, inputs.chunks, inputs.fixes, inputs.ranges, off)
    if smooth:
        out.poses.extend(tr.smoothed())
    counters = tr.snapshot().counters
    return Processed(out, {str(k): int(v) for k, v in counters.items()}, _plain(tr.magcal_state()))


def _plain(v: Any) -> Any:
    """JSON-ready copy of a magcal state (numpy to lists)."""
    if v is None:
        return None
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def reprocess(store: Any, session_id: str, variant: str, overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Run a session's stored raw data through the tracker with ``overrides`` and store it as ``variant``.

    The raw data is only read; the variant keeps the smoothed track too (source ``smoothed``).
    Returns a summary (variant, settings, counts). Raises SettingsError for bad overrides,
    ValueError for a bad variant name, the store's NotFound for an unknown session.
    """
    if not VARIANT_NAME.match(variant) or variant == LIVE:
        raise ValueError(f"variant: 1-64 letters, digits, '_', '-' or '.', and not {LIVE!r}")
    settings = settings_with(overrides)
    inputs = store.session_inputs(session_id)
    try:
        res = process_inputs(inputs, settings, smooth=True)
    except (ValueError, TypeError, ArithmeticError, IndexError, KeyError) as e:
        # settings come from the network: a combination the tracker cannot run is the caller's error
        raise TrackerRunError(
            f"the tracker could not run with these settings: {type(e).__name__}: {e}"
        ) from e
    store.put_variant(session_id, variant, res.output)
    meta = {"settings": _plain(dict(overrides)), "counters": res.counters, "magcal_state": res.magcal_state}
    store.put_reference(session_id, VARIANT_META_PREFIX + variant, meta)
    return {
        "session": session_id,
        "variant": variant,
        "settings": meta["settings"],
        "poses": sum(1 for p in res.output.poses if p.source != SMOOTHED),
        "steps": len(res.output.steps),
        "events": len(res.output.events),
        "counters": res.counters,
    }


def put_reference(store: Any, session_id: str, ref: Reference) -> None:
    """Store a session's reference (replacing an earlier one)."""
    store.session(session_id)  # NotFound for an unknown session
    store.put_reference(session_id, REFERENCE_NAME, ref.to_dict())


def put_labels(store: Any, session_id: str, labels: ActivityLabels) -> None:
    """Store a session's activity labels (replacing earlier ones)."""
    store.session(session_id)
    store.put_reference(
        session_id, LABELS_NAME, {"t_ns": labels.t_ns.tolist(), "labels": list(labels.labels)}
    )


def labels_from_dict(d: Mapping[str, Any]) -> ActivityLabels:
    """``{"t_ns": [...], "labels": ["still"|"motion", ...]}``: each label holds until the next time."""
    if not isinstance(d, Mapping):
        raise ValueError("labels: expected a JSON object {t_ns: [...], labels: [...]}")
    t, lab = d.get("t_ns"), d.get("labels")
    if not isinstance(t, list) or not isinstance(lab, list):
        raise ValueError("labels: expected lists t_ns and labels")
    bad = sorted({str(x) for x in lab} - {"still", "motion"})
    if bad:
        raise ValueError(f"labels.labels: expected 'still' or 'motion', got {bad[:3]}")
    try:
        times = np.array([int(x) for x in t], dtype=np.int64)
    except (TypeError, ValueError, OverflowError) as e:
        raise ValueError("labels.t_ns: expected integers (epoch ns)") from e
    return ActivityLabels(times, tuple(str(x) for x in lab))


def load_report_input(
    store: Any,
    session_id: str,
    reference: Reference | None = None,
    labels: ActivityLabels | None = None,
    recompute_live_state: bool = True,
) -> ReportInput:
    """A stored session as a ReportInput: every variant (live first), raw-data facts, the stored
    reference and labels (``reference`` / ``labels`` given here win over stored ones)."""
    info = store.session(session_id)
    inputs = store.session_inputs(session_id)
    names = store.variants(session_id)
    names = ([LIVE] if LIVE in names else []) + [n for n in names if n != LIVE]
    if not names:
        names = [LIVE]
    variants = []
    for name in names:
        out = store.session_output(session_id, name)
        meta = store.reference(session_id, VARIANT_META_PREFIX + name)
        note = ""
        smoothed = out.on_site(SMOOTHED)  # a re-processed variant keeps its own
        if meta is None and recompute_live_state and inputs.chunks:
            res = process_inputs(inputs, TrackerSettings(), smooth=True)
            meta = {"settings": {}, "counters": res.counters, "magcal_state": res.magcal_state}
            smoothed = res.output.on_site(SMOOTHED)
            note = (
                "Tracks and events as tracked live; counters, magnetometer calibration and the smoothed "
                "track from re-processing the stored raw data with default settings (the live tracker "
                "does not keep them)."
            )
        meta = meta or {}
        variants.append(
            VariantData(
                name=name,
                tracks={**{s: out.on_site(s) for s in ("fused", "pdr", "uwb")}, SMOOTHED: smoothed},
                steps=out.steps,
                events=out.events,
                settings=meta.get("settings") or {},
                counters=meta.get("counters") or {},
                magcal_state=meta.get("magcal_state"),
                note=note,
            )
        )
    if reference is None:
        stored = store.reference(session_id, REFERENCE_NAME)
        reference = Reference.from_dict(stored) if stored else None
    if labels is None:
        stored = store.reference(session_id, LABELS_NAME)
        labels = labels_from_dict(stored) if stored else None
    person = None
    if info.person_id is not None:
        try:
            p = store.person(info.person_id)
            person = p.name or p.id
        except NotFound:  # a session whose person was removed still gets a report
            person = info.person_id
    duration = None
    if info.started_ns is not None and info.ended_ns is not None:
        duration = (info.ended_ns - info.started_ns) / NS
    quality = DataQualityInput.from_inputs(inputs)
    safety = safety_input(store, info, inputs.site, variants)
    return ReportInput(
        meta=SessionMeta(
            session_id=info.id,
            person=person,
            device=info.device_id,
            tag=info.tag_id,
            start_ns=info.started_ns,
            duration_s=duration,
        ),
        variants=variants,
        site=inputs.site,
        quality=quality,
        reference=reference,
        labels=labels,
        safety=safety,
    )


def safety_input(store: Any, info: Any, site: Any, variants: list[VariantData]) -> SafetyInput:
    """The session's stored events, the fences in force now (site zones, then API fences: an API
    fence replaces a zone of its id, as in the server) and the robot states within the session's span.

    info: the ``SessionInfo``. The span (epoch ns) covers its samples (phone clock), its receipt
    (server clock, the robots' clock) and its tracks: robots keep the server's time, phones their own.
    """
    events = [event_from_omlox(e.omlox) for e in store.events(session_id=info.id, limit=REPORT_MAX_EVENTS)]
    fences: dict[str, Any] = {}
    if site is not None and site.zones:
        try:
            kind = str(store.safety_settings().get("default_kind", "zone"))
            fences = {f.id: f for f in fences_from_site_zones(site.zones, kind)}
        except FenceError:
            fences = {}  # the server does not use them either (it logs why)
    fences.update({f.id: f for f in store.fences()})
    tracks = [v.track(s) for v in variants for s in SOURCES]
    times = [int(t) for tr in tracks if len(tr) for t in (tr.t_ns[0], tr.t_ns[-1])]
    times += [t for t in (info.started_ns, info.ended_ns, info.first_received_ns, info.last_received_ns) if t]
    robots = store.robot_states(min(times), max(times)) if times else []
    return SafetyInput(tuple(fences.values()), events, robots)
