"""Schemathesis hooks for ``tests/test_server_schema_fuzz.py``: rules between the fields of one body
that JSON Schema cannot state (the OpenAPI schema states them in words, in the descriptions).

A schema-valid body that breaks one of these rules is answered 422 with the rule's message; the
hook drops exactly that failure ("Schema-valid request rejected"), by the message, and nothing else:

- times do not go backwards within one sensor's (one tag's) stream of a message;
- columns have one length (``t_ns``, ``x``, ``y``, ``z`` of a sensor; ``t_ns`` and ``labels``;
  ``t_ns``, ``x`` and ``y`` of a reference track); labels change at times that do not decrease, a
  reference track's times increase strictly;
- an inter-anchor range joins two different anchors.

It also drops the same failure for an integer just beyond a 64-bit bound (2⁶³ − 1, −2⁶³) that
schemathesis generated as valid: it compares such integers as doubles, in which 2⁶³ − 1 + 192 is
2⁶³ − 1.

Loaded by the schemathesis CLI through ``SCHEMATHESIS_HOOKS=schemathesis_hooks``.
"""

from __future__ import annotations

import json
import re
from typing import Any

import schemathesis

#: The 422 messages of the rules above, by operation path.
CROSS_FIELD_RULES: dict[str, re.Pattern[str]] = {
    "/api/v1/ingest/imu": re.compile(r"has \d+ values, t_ns has \d+|time goes backwards within the message"),
    "/api/v1/ingest/sensorlogger": re.compile(r"time goes backwards within the message"),
    "/api/v1/ingest/uwb": re.compile(r"time goes backwards"),
    "/api/v1/sessions/{session_id}/labels": re.compile(r"must have the same length|must not decrease"),
    "/api/v1/sessions/{session_id}/reference": re.compile(
        r"must have the same length|must increase strictly"
    ),
    "/api/v1/site/calibrate": re.compile(r"a and b are the same anchor"),
}
#: The signed 64-bit range every integer of the API lies in.
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1


def _beyond_int64(v: Any) -> bool:
    """Whether ``v`` (a decoded JSON body) holds an integer outside the signed 64-bit range."""
    if isinstance(v, dict):
        return any(_beyond_int64(x) for x in v.values())
    if isinstance(v, list):
        return any(_beyond_int64(x) for x in v)
    if isinstance(v, float) and v.is_integer():
        return not INT64_MIN <= int(v) <= INT64_MAX
    return isinstance(v, int) and not isinstance(v, bool) and not INT64_MIN <= v <= INT64_MAX


#: The failure this hook may drop.
POSITIVE_REJECTED = "ST202"


def _detail(response: Any) -> str:
    text = response.text if isinstance(getattr(response, "text", None), str) else ""
    try:
        return str(json.loads(text).get("detail", ""))
    except (ValueError, AttributeError):
        return text  # the Sensor Logger route's 499 is plain text


@schemathesis.hook
def filter_failure(ctx: Any, failure: Any, case: Any, response: Any) -> bool:
    """Keep every failure but a 422 for breaking a cross-field rule of :data:`CROSS_FIELD_RULES`."""
    if getattr(failure, "code", "") != POSITIVE_REJECTED or response is None:
        return True
    if response.status_code not in (422, 499):
        return True
    detail = _detail(response)
    if _beyond_int64(getattr(case, "body", None)):
        return False
    rule = CROSS_FIELD_RULES.get(case.operation.path)
    return rule is None or rule.search(detail) is None
