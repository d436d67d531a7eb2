"""What a subscription sends after ``subscribe``: views paced by a :class:`ViewPacer` and
resync requests, queued by the caller and taken by the one sender of a connection (the
WebSocket's sender thread or task, or the request iterator of a gRPC ``Watch`` call), so two
threads never write to one connection.

:class:`Outbox` serves the sync client (a condition variable), :class:`AsyncOutbox` the
asyncio one (an event); both hand out ``rigstream.v1.ClientMessage`` messages, and
:func:`watch_request` puts one into ``WatchRequest``'s envelope.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from collections import deque

from rigstream.v1 import stream_pb2
from rigstream.view import View, ViewPacer


def view_message(view: View) -> stream_pb2.ClientMessage:
    """``ClientMessage{view}``."""
    return stream_pb2.ClientMessage(view=view.to_proto())


def resync_message() -> stream_pb2.ClientMessage:
    """``ClientMessage{resync}``."""
    return stream_pb2.ClientMessage(resync=stream_pb2.Resync())


def watch_request(m: stream_pb2.ClientMessage) -> stream_pb2.WatchRequest:
    """The same message in ``StreamService.Watch``'s request envelope."""
    kind = m.WhichOneof("message")
    if kind == "view":
        return stream_pb2.WatchRequest(view=m.view)
    if kind == "resync":
        return stream_pb2.WatchRequest(resync=m.resync)
    return stream_pb2.WatchRequest(subscribe=m.subscribe)


class _Queue:
    """The state both outboxes share: messages ready now, the pacer's pending view, closed."""

    def __init__(self, pacer: ViewPacer) -> None:
        self.pacer = pacer
        self.ready: deque[stream_pb2.ClientMessage] = deque()
        self.closed = False

    def offer_view(self, view: View) -> None:
        now = self.pacer.offer(view)
        if now is not None:
            self.ready.append(view_message(now))

    def take(self) -> tuple[stream_pb2.ClientMessage | None, float | None]:
        """The next message to send and, when there is none, how long until the pending
        view's slot opens (``None``: wait until poked)."""
        if self.ready:
            return self.ready.popleft(), None
        view, wait = self.pacer.due()
        return (view_message(view) if view is not None else None), wait


class Outbox:
    """A connection's outgoing messages (sync): :meth:`next` blocks until one is due."""

    def __init__(self, pacer: ViewPacer) -> None:
        self._q = _Queue(pacer)
        self._cond = threading.Condition()

    def view(self, view: View) -> None:
        """Queues a view: sent at once if its slot is open, else when it opens (newest wins)."""
        with self._cond:
            self._q.offer_view(view)
            self._cond.notify_all()

    def resync(self) -> None:
        """Queues a resync request."""
        with self._cond:
            self._q.ready.append(resync_message())
            self._cond.notify_all()

    def close(self) -> None:
        """Ends :meth:`next` (it returns ``None``)."""
        with self._cond:
            self._q.closed = True
            self._cond.notify_all()

    def next(self) -> stream_pb2.ClientMessage | None:
        """The next message to send, waiting for it; ``None`` once closed."""
        with self._cond:
            while not self._q.closed:
                m, wait = self._q.take()
                if m is not None:
                    return m
                self._cond.wait(wait)
            return None


class AsyncOutbox:
    """A connection's outgoing messages (asyncio): ``await`` :meth:`next` until one is due."""

    def __init__(self, pacer: ViewPacer) -> None:
        self._q = _Queue(pacer)
        self._poked = asyncio.Event()

    def view(self, view: View) -> None:
        """Queues a view: sent at once if its slot is open, else when it opens (newest wins)."""
        self._q.offer_view(view)
        self._poked.set()

    def resync(self) -> None:
        """Queues a resync request."""
        self._q.ready.append(resync_message())
        self._poked.set()

    def close(self) -> None:
        """Ends :meth:`next` (it returns ``None``)."""
        self._q.closed = True
        self._poked.set()

    async def next(self) -> stream_pb2.ClientMessage | None:
        """The next message to send, waiting for it; ``None`` once closed."""
        while not self._q.closed:
            m, wait = self._q.take()
            if m is not None:
                return m
            self._poked.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._poked.wait(), wait)
        return None
