"""Between the MAVLink loop and the bus: a bounded queue and one publishing thread.

The loop must never wait for the bus (a congested router would stall the setpoint
stream), and the bus should not lose what the bridge reports (a DROP publisher loses
messages to a slow subscriber under load). So the loop hands messages to ``Outbox.put``,
which never blocks; one thread publishes them with a blocking (BLOCK congestion control)
publisher. Only a full queue drops, and that is counted (``dropped``), as are messages
the publisher refused (``errors``).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from typing import Protocol

from shapeform.protocols.messages import Message

__all__ = ["PublisherLike", "Outbox"]

_log = logging.getLogger(__name__)
_STOP = ("", None)


class PublisherLike(Protocol):
    def put(self, key: str, msg: Message) -> None: ...


class Outbox:
    """``put`` from any thread; a worker publishes in order. ``threaded=False``: at once."""

    def __init__(
        self, publisher: PublisherLike, *, maxsize: int = 10_000, threaded: bool = True
    ) -> None:
        self.publisher = publisher
        self.dropped = 0
        self.errors = 0
        self._queue: queue.Queue[tuple[str, Message | None]] = queue.Queue(maxsize=maxsize)
        self._thread: threading.Thread | None = None
        if threaded:
            self._thread = threading.Thread(target=self._run, name="bridge-outbox", daemon=True)
            self._thread.start()

    def put(self, key: str, msg: Message) -> None:
        """Queue ``msg`` for ``key`` (never blocks; a full queue drops it, counted)."""
        if self._thread is None:
            self._publish(key, msg)
            return
        try:
            self._queue.put_nowait((key, msg))
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        while True:
            key, msg = self._queue.get()
            if msg is None:
                return
            self._publish(key, msg)

    def _publish(self, key: str, msg: Message) -> None:
        try:
            self.publisher.put(key, msg)
        except Exception as exc:  # a refused or unsendable message is counted, never raised
            self.errors += 1
            if self.errors <= 10:
                _log.warning("not published on %s: %r", key, exc)

    def close(self, *, timeout: float = 1.0) -> None:
        """Publish what is queued for up to ``timeout`` s in all, then leave the worker.

        Bounded, so that a stopping bridge exits well within a launcher's SIGTERM grace
        even when the bus is congested (the worker is a daemon thread).
        """
        if self._thread is None:
            return
        deadline = time.monotonic() + timeout
        try:
            self._queue.put(_STOP, timeout=timeout)
        except queue.Full:
            pass
        self._thread.join(max(0.0, deadline - time.monotonic()))
        self._thread = None
