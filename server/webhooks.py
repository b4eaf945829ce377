"""Webhooks: every safety event POSTed as its omlox JSON to each configured URL.

One queue and one delivery task per URL, so a slow or dead receiver delays only itself. A failed
POST (connection error, timeout, non-2xx) is retried with exponential back-off; when the retries are
spent the event is counted failed and the next one is tried. A full queue loses its oldest event
(counted dropped). Nothing here is awaited by tracking or ingest: :meth:`WebhookSender.offer` only
puts into queues.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import httpx

log = logging.getLogger("humantrack.webhooks")


@dataclass(frozen=True)
class WebhookSettings:
    """Delivery settings. Times in seconds."""

    #: One POST's timeout (s): a receiver slower than this counts as failed for that attempt.
    timeout_s: float = 5.0
    #: Retries after the first attempt; with the back-off below the last is ~31 s after the first.
    retries: int = 5
    #: First back-off (s), doubled after each failed attempt, at most ``max_backoff_s``.
    backoff_s: float = 1.0
    max_backoff_s: float = 30.0
    #: Events waiting per URL before the oldest is dropped.
    queue_max: int = 10000


class WebhookSender:
    """Deliver events to URLs (module docstring). ``start()`` in the event loop, ``offer()``, ``stop()``."""

    def __init__(
        self,
        urls: Sequence[str],
        settings: WebhookSettings | None = None,
        count: Callable[[str, int], None] | None = None,
        transport: httpx.AsyncBaseTransport | None = None,
    ) -> None:
        self.urls = tuple(dict.fromkeys(urls))
        self.settings = settings or WebhookSettings()
        self._count = count or (lambda result, n: None)
        self._transport = transport
        self._queues: dict[str, asyncio.Queue[dict[str, Any]]] = {}
        self._tasks: list[asyncio.Task[None]] = []
        self._client: httpx.AsyncClient | None = None

    async def start(self) -> None:
        if not self.urls:
            return
        self._client = httpx.AsyncClient(timeout=self.settings.timeout_s, transport=self._transport)
        for url in self.urls:
            q: asyncio.Queue[dict[str, Any]] = asyncio.Queue(maxsize=self.settings.queue_max)
            self._queues[url] = q
            self._tasks.append(asyncio.ensure_future(self._deliver(url, q)))

    async def stop(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t
        self._tasks.clear()
        if self._client is not None:
            await self._client.aclose()
            self._client = None

    def offer(self, event: dict[str, Any]) -> None:
        """Queue one event for every URL (call in the event loop; never waits)."""
        for q in self._queues.values():
            if q.full():
                with contextlib.suppress(asyncio.QueueEmpty):
                    q.get_nowait()
                    self._count("dropped", 1)
            q.put_nowait(event)

    def pending(self) -> int:
        return sum(q.qsize() for q in self._queues.values())

    async def _deliver(self, url: str, q: asyncio.Queue[dict[str, Any]]) -> None:
        st = self.settings
        assert self._client is not None
        while True:
            event = await q.get()
            delay = st.backoff_s
            for attempt in range(st.retries + 1):
                try:
                    r = await self._client.post(url, json=event)
                    if 200 <= r.status_code < 300:
                        self._count("ok", 1)
                        break
                    why = f"HTTP {r.status_code}"
                except httpx.HTTPError as e:
                    why = f"{type(e).__name__}: {e}"
                if attempt == st.retries:
                    self._count("failed", 1)
                    log.warning("webhook %s: event %s not delivered (%s)", url, event.get("id"), why)
                    break
                self._count("retried", 1)
                await asyncio.sleep(delay)
                delay = min(delay * 2, st.max_backoff_s)
