"""The rigstream client: control calls over gRPC, pose subscriptions over gRPC or WebSocket
that yield decoded numpy poses, with reconnection and resync. Sync (:class:`Client`) and
asyncio (:class:`AsyncClient`) flavours share the decoding (:class:`FrameDecoder`) and the
control calls (``calls.py``), so they take the same arguments and return the same
dataclasses (``results.py``).

Errors the server returns are raised as :class:`RigstreamError` subclasses (``errors.py``)
carrying the server's status name and message.

A subscription may carry a view (``view.py``: a camera and a byte budget) and change it while
it streams (:meth:`Subscription.set_view`): over WebSocket as ``ClientMessage.view``, over
gRPC on ``StreamService.Watch`` (taken when a view is given, or with ``watch=True``). Views
leave at most 10 a second, the newest winning (``outbox.py``); a refused one is kept in
``view_rejections`` and the stream goes on.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import threading
import time
import urllib.error
import urllib.request
from collections import deque
from collections.abc import AsyncIterator, Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, TypeVar

import grpc
import numpy as np

from rigstream import calls
from rigstream.calls import Call
from rigstream.codec import Decoder, current_pose, read_layout
from rigstream.commands import CommandLike
from rigstream.errors import (
    FailedPreconditionError,
    InvalidArgumentError,
    NotFoundError,
    PermissionDeniedError,
    ResourceExhaustedError,
    RigstreamError,
    StreamClosedError,
    UnauthenticatedError,
    UnavailableError,
    from_rpc_error,
)
from rigstream.live import AsyncLivePush, LivePush, push_request
from rigstream.outbox import AsyncOutbox, Outbox, watch_request
from rigstream.poses import CharacterPose, Skeleton
from rigstream.results import Ack, AssetInfo, Scene, SceneState, Tenant, Ticket, Token
from rigstream.v1 import (
    control_pb2_grpc,
    live_pb2,
    skeleton_pb2,
    stream_pb2,
    stream_pb2_grpc,
    types_pb2,
)
from rigstream.view import Camera, View, ViewPacer, ViewRejection

__all__ = [
    "AsyncClient",
    "AsyncSubscription",
    "Client",
    "Event",
    "FailedPreconditionError",
    "Frame",
    "FrameDecoder",
    "InvalidArgumentError",
    "NotFoundError",
    "PermissionDeniedError",
    "ResourceExhaustedError",
    "RigstreamError",
    "StreamClosedError",
    "Subscription",
    "UnauthenticatedError",
    "UnavailableError",
    "subscribe_request",
]

T = TypeVar("T")

_PROFILES = {
    "exact": types_pb2.PROFILE_EXACT,
    "preview": types_pb2.PROFILE_PREVIEW,
    "raw": types_pb2.PROFILE_RAW,
    "crowd": types_pb2.PROFILE_CROWD,
}
MAX_MESSAGE_BYTES = 64 << 20
#: Refusals a subscription keeps in ``view_rejections`` (the oldest go first).
VIEW_REJECTIONS_KEPT = 256


@dataclass
class Event:
    """A controller event (docs/scenarios.md)."""

    tick: int
    sub_tick: float
    character_id: int
    layer: int
    kind: str  # e.g. "CLIP_LOOPED"
    clip: str
    marker: str


@dataclass
class Frame:
    """One streamed tick: every subscribed character's decoded pose."""

    scene_id: str
    tick: int
    sim_time_s: float
    server_time_unix_ns: int
    received_unix_ns: int
    characters: dict[int, CharacterPose]
    events: list[Event] = field(default_factory=list)
    removed: list[int] = field(default_factory=list)
    skipped_ticks: int = 0
    resynced: bool = False
    #: Live characters: id → (the pushed sample's number its pose shows, when that sample
    #: was sent, Unix ns).
    live: dict[int, tuple[int, int]] = field(default_factory=dict)

    @property
    def latency_s(self) -> float:
        """Seconds from the server publishing the frame to this client decoding it."""
        return (self.received_unix_ns - self.server_time_unix_ns) / 1e9


class FrameDecoder:
    """Turns a subscription's server messages into :class:`Frame` objects, and keeps the
    views the server refused (``view_rejections``, each also passed to
    ``on_view_rejected`` when set)."""

    def __init__(self, on_view_rejected: Callable[[ViewRejection], None] | None = None) -> None:
        self._chars: dict[int, tuple[Skeleton, Decoder, np.ndarray | None]] = {}
        # Skeletons by ``skeleton_id``: a stream sends each in full once, then only its id.
        self._skeletons: dict[int, Skeleton] = {}
        self.ack: stream_pb2.SubscribeAck | None = None
        #: Refused views, oldest first (the last :data:`VIEW_REJECTIONS_KEPT`); kept across
        #: reconnects.
        self.view_rejections: deque[ViewRejection] = deque(maxlen=VIEW_REJECTIONS_KEPT)
        #: Called with each refused view as it is read.
        self.on_view_rejected = on_view_rejected

    def reset(self) -> None:
        """Forgets every character (a new connection starts from keyframes)."""
        self._chars.clear()
        self._skeletons.clear()

    def _skeleton_of(self, d: skeleton_pb2.SkeletonDescription) -> Skeleton:
        """The skeleton a ``CharacterAdded`` names: read from a full description (and kept by
        its ``skeleton_id``), or the one this stream sent before with that id."""
        if d.joints or not d.skeleton_id:
            sk = Skeleton.from_description(d)
            if d.skeleton_id:
                self._skeletons[d.skeleton_id] = sk
            return sk
        sk = self._skeletons.get(d.skeleton_id)
        if sk is None:
            raise ValueError(
                f"CharacterAdded names skeleton {d.skeleton_id}, which this stream has not sent"
            )
        return sk

    def apply(self, m: stream_pb2.ServerMessage) -> Frame | None:
        """Applies one message; returns a frame for ``Frame`` messages.

        Raises :class:`StreamClosedError` for a ``Close`` message.
        """
        kind = m.WhichOneof("message")
        if kind == "ack":
            self.ack = m.ack
            return None
        if kind == "character_added":
            a = m.character_added
            sk = self._skeleton_of(a.skeleton)
            coded = np.array(a.coded_joints, dtype=np.int64) if a.coded_joints else None
            self._chars[a.character_id] = (sk, Decoder(read_layout(a.skeleton.codec_layout)), coded)
            return None
        if kind == "close":
            raise StreamClosedError(m.close.code, m.close.reason)
        if kind == "view_rejected":
            r = ViewRejection.from_proto(m.view_rejected)
            self.view_rejections.append(r)
            if self.on_view_rejected is not None:
                self.on_view_rejected(r)
            return None
        if kind != "frame":
            return None
        f = m.frame
        received = time.time_ns()
        poses: dict[int, CharacterPose] = {}
        keyframes = 0
        for c in f.characters:
            sk, dec, coded = self._chars[c.character_id]
            if dec.decode(f.tick, c.payload) == "keyframe":
                keyframes += 1
            nodes, morph, _ = current_pose(dec)
            local = sk.rest.copy()
            if coded is None:
                local[:] = nodes[1:]
            else:
                local[coded] = nodes[1:]
            poses[c.character_id] = CharacterPose(c.character_id, sk, nodes[0], local, morph)
        for r in f.removed_characters:
            self._chars.pop(r, None)
        events = [
            Event(
                e.tick,
                e.sub_tick,
                e.character_id,
                e.layer,
                stream_pb2.EventKind.Name(e.kind).removeprefix("EVENT_KIND_"),
                e.clip,
                e.marker,
            )
            for e in f.events
        ]
        return Frame(
            scene_id=f.scene_id,
            tick=f.tick,
            sim_time_s=f.sim_time_s,
            server_time_unix_ns=f.server_time_unix_ns,
            received_unix_ns=received,
            characters=poses,
            events=events,
            removed=list(f.removed_characters),
            skipped_ticks=f.skipped_ticks,
            resynced=keyframes > 0 and f.skipped_ticks > 0,
            live={m.character_id: (m.sequence, m.sent_unix_ns) for m in f.live},
        )


def subscribe_request(
    scene_id: str,
    *,
    profile: str = "preview",
    rate_divisor: int = 1,
    characters: list[int] | None = None,
    interest: tuple[tuple[float, float, float], float] | None = None,
    joints: list[str] | None = None,
    events: bool = False,
    view: View | None = None,
) -> stream_pb2.SubscribeRequest:
    """Builds a ``SubscribeRequest`` (docs/service.md, "Streaming"); ``view`` is the first view
    (docs/viewer-budgets.md: with one, ``rate_divisor`` and ``joints`` are the finest a tier
    may use)."""
    if profile not in _PROFILES:
        raise ValueError(f"profile must be one of {sorted(_PROFILES)}, got {profile!r}")
    req = stream_pb2.SubscribeRequest(
        scene_id=scene_id,
        profile=_PROFILES[profile],
        rate_divisor=rate_divisor,
        character_ids=characters or [],
        joints=joints or [],
        events=events,
    )
    if interest is not None:
        (x, y, z), r = interest
        req.interest.center.x, req.interest.center.y, req.interest.center.z = x, y, z
        req.interest.radius = r
    if view is not None:
        req.view.CopyFrom(view.to_proto())
    return req


def _next_view(
    last: View | None, view: View | None, camera: Camera | None, budget_bytes_per_s: int | None
) -> View:
    """What ``set_view`` sends: ``view``, or ``last`` with the camera or budget given."""
    if view is not None:
        if camera is not None or budget_bytes_per_s is not None:
            raise ValueError("pass a View, or camera= and budget_bytes_per_s=, not both")
        return view
    if last is None:
        if camera is None or budget_bytes_per_s is None:
            raise ValueError("the first view needs both camera= and budget_bytes_per_s=")
        return View(camera, budget_bytes_per_s)
    if camera is not None:
        last = replace(last, camera=camera)
    if budget_bytes_per_s is not None:
        last = replace(last, budget_bytes_per_s=budget_bytes_per_s)
    return last


class _Views:
    """A subscription's views, shared by the sync and async flavours: the pacer, the newest
    view set, and the newest one within the documented limits (a reconnect subscribes with
    it, since a first view the server refuses refuses the subscription)."""

    def __init__(self, req: stream_pb2.SubscribeRequest, transport: str, watch: bool) -> None:
        self.req, self.transport = req, transport
        self.watch = watch or req.HasField("view")
        self.pacer = ViewPacer()
        self.latest: View | None = None
        self.valid: View | None = None

    def first(self, view: View | None) -> None:
        self.latest = view
        if view is not None and view.check() is None:
            self.valid = view

    def next(
        self, view: View | None, camera: Camera | None, budget_bytes_per_s: int | None
    ) -> View:
        if self.transport == "grpc" and not self.watch:
            raise ValueError(
                "this gRPC subscription runs on Subscribe, which takes no views: "
                "subscribe with view= or watch=True (StreamService.Watch)"
            )
        v = _next_view(self.latest, view, camera, budget_bytes_per_s)
        self.first(v)
        return v

    def request(self) -> stream_pb2.SubscribeRequest:
        """The subscribe request of a new connection: with the newest valid view, if any."""
        if self.valid is None:
            return self.req
        req = stream_pb2.SubscribeRequest()
        req.CopyFrom(self.req)
        req.view.CopyFrom(self.valid.to_proto())
        return req


# Close codes after which a new connection is pointless.
_FINAL_CLOSES = {4003, 4004, 4400, 4429, 1002, 1008, 1009}


class Subscription:
    """A pose subscription (sync): iterate it for :class:`Frame` objects, or pass it to
    :func:`rigstream.collect`; reconnects (with a keyframe resync, and the newest valid view)
    when the connection drops, up to ``max_reconnects`` times in a row. A ``with`` block
    closes it.

    :meth:`set_view` changes the view while it streams (paced to 10 a second, newest wins);
    views the server refuses land in :attr:`view_rejections` (and ``on_view_rejected``) as
    the frames are read, and the stream goes on with the last valid view."""

    def __init__(
        self,
        client: Client,
        req: stream_pb2.SubscribeRequest,
        transport: str,
        reconnect: bool,
        max_reconnects: int,
        *,
        watch: bool = False,
        on_view_rejected: Callable[[ViewRejection], None] | None = None,
        view: View | None = None,
    ) -> None:
        if transport not in ("grpc", "ws"):
            raise ValueError("transport must be 'grpc' or 'ws'")
        self._client, self.transport = client, transport
        self._views = _Views(req, transport, watch)
        self._views.first(view)
        self._reconnect, self._max = reconnect, max_reconnects
        self.decoder = FrameDecoder(on_view_rejected)
        self.reconnects = 0
        self._conn: object = None
        self._outbox: Outbox | None = None
        self._closed = False
        self._messages = self._connect()
        self._frames: Iterator[Frame] | None = None

    @property
    def view(self) -> View | None:
        """The newest view set (sent, or waiting for its slot)."""
        return self._views.latest

    @property
    def view_rejections(self) -> deque[ViewRejection]:
        """Views the server refused, oldest first, as read with the frames."""
        return self.decoder.view_rejections

    @property
    def view_pacer(self) -> ViewPacer:
        """The pacer of this subscription's views (``sent`` and ``coalesced`` count them)."""
        return self._views.pacer

    def set_view(
        self,
        view: View | None = None,
        *,
        camera: Camera | None = None,
        budget_bytes_per_s: int | None = None,
    ) -> View:
        """Sends a new view: ``view``, or the last one with ``camera`` and/or
        ``budget_bytes_per_s`` changed (the first needs both). Sent at once when the last
        went out at least 100 ms ago, else when that slot opens, replaced by any newer view
        set meanwhile; returns the view set. A refusal comes back in
        :attr:`view_rejections`. Raises ``ValueError`` on a gRPC subscription that runs on
        ``Subscribe`` (subscribe with ``view=`` or ``watch=True``)."""
        v = self._views.next(view, camera, budget_bytes_per_s)
        if self._outbox is not None:
            self._outbox.view(v)
        else:
            self._views.pacer.offer(v)
        return v

    def _connect(self) -> Iterator[stream_pb2.ServerMessage]:
        """Opens a connection and waits for the server's acknowledgement, so frames of ticks
        after this call returns are not missed."""
        try:
            messages = self._open()
            for m in messages:
                self.decoder.apply(m)
                if self.decoder.ack is not None:
                    return messages
        except grpc.RpcError as e:
            raise from_rpc_error(e) from None
        raise UnavailableError("UNAVAILABLE", "the stream ended before its acknowledgement")

    def _open(self) -> Iterator[stream_pb2.ServerMessage]:
        self.decoder.reset()
        self.decoder.ack = None
        if self._outbox is not None:
            self._outbox.close()
        self._outbox = None
        req = self._views.request()
        if self.transport == "grpc" and not self._views.watch:
            call = self._client._stream.Subscribe(req, metadata=self._client._metadata)
            self._conn = call
            return iter(call)
        # A view set before this connection and not sent yet goes out of the new outbox
        # when its slot opens (the pacer is the subscription's).
        outbox = Outbox(self._views.pacer)
        self._outbox = outbox
        if self.transport == "grpc":

            def requests() -> Iterator[stream_pb2.WatchRequest]:
                yield stream_pb2.WatchRequest(subscribe=req)
                while (m := outbox.next()) is not None:
                    yield watch_request(m)

            call = self._client._stream.Watch(requests(), metadata=self._client._metadata)
            self._conn = call
            return iter(call)
        from websockets.sync.client import connect

        # Entered as a context manager (websockets 17 asks for it); closed by
        # drop_connection/close or when the connection ends.
        ws = contextlib.ExitStack().enter_context(
            connect(
                self._client.ws_url(req.scene_id),
                additional_headers={"Authorization": f"Bearer {self._client.token}"},
                max_size=MAX_MESSAGE_BYTES,
            )
        )
        self._conn = ws
        ws.send(stream_pb2.ClientMessage(subscribe=req).SerializeToString())
        threading.Thread(target=_send_all, args=(outbox, ws), daemon=True).start()

        def messages() -> Iterator[stream_pb2.ServerMessage]:
            from websockets.exceptions import ConnectionClosed

            try:
                for data in ws:
                    yield stream_pb2.ServerMessage.FromString(data)
            except ConnectionClosed as e:
                rcvd = e.rcvd
                if rcvd is not None and rcvd.code != 1000:
                    raise StreamClosedError(rcvd.code, rcvd.reason) from None
                raise UnavailableError("UNAVAILABLE", "the WebSocket closed") from None

        return messages()

    def drop_connection(self) -> None:
        """Closes the current connection underneath (the next read reconnects)."""
        if self._outbox is not None:
            self._outbox.close()
        c = self._conn
        if c is None:
            return
        if self.transport == "grpc":
            c.cancel()
        else:
            c.close()

    def resync(self) -> None:
        """Asks for keyframes of every character (WebSocket, or gRPC on ``Watch``)."""
        if self._outbox is not None:
            self._outbox.resync()

    def close(self) -> None:
        """Ends the subscription."""
        self._closed = True
        self.drop_connection()

    def __enter__(self) -> Subscription:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __iter__(self) -> Iterator[Frame]:
        """The subscription's frames: one iterator for the subscription's life, so a loop
        that breaks and a later one (or :func:`rigstream.collect` twice) continue where the
        last stopped."""
        if self._frames is None:
            self._frames = self._read_frames()
        return self._frames

    def _read_frames(self) -> Iterator[Frame]:
        failures = 0
        while not self._closed:
            # Set when the address itself failed (not a drop this client asked for).
            unreachable = False
            try:
                messages, self._messages = self._messages, None
                if messages is None:
                    messages = self._connect()
                for m in messages:
                    f = self.decoder.apply(m)
                    if f is not None:
                        failures = 0
                        yield f
                return
            except grpc.RpcError as e:
                if self._closed:
                    return
                err = from_rpc_error(e)
                if (
                    e.code()
                    not in (
                        grpc.StatusCode.UNAVAILABLE,
                        grpc.StatusCode.CANCELLED,
                        grpc.StatusCode.RESOURCE_EXHAUSTED,
                    )
                    or not self._reconnect
                ):
                    raise err from None
                unreachable = e.code() == grpc.StatusCode.UNAVAILABLE
            except StreamClosedError as e:
                if self._closed:
                    return
                if e.code in _FINAL_CLOSES or not self._reconnect:
                    raise
                # The server is going away (1001) or the connection broke (1006).
                unreachable = e.code in (1001, 1006)
            except (UnavailableError, OSError):
                if self._closed:
                    return
                if not self._reconnect:
                    raise
                unreachable = True
            failures += 1
            self.reconnects += 1
            if failures > self._max:
                raise UnavailableError("UNAVAILABLE", f"gave up after {self._max} reconnects")
            # Another edge of the cluster, when several were given and this one failed.
            if unreachable:
                self._client.next_address()
            time.sleep(min(2.0, 0.05 * 2**failures))


def _send_all(outbox: Outbox, ws: Any) -> None:
    """A WebSocket connection's sender thread: each queued message until the outbox closes or
    the connection does (the reader then sees the close)."""
    from websockets.exceptions import ConnectionClosed

    while (m := outbox.next()) is not None:
        try:
            ws.send(m.SerializeToString())
        except (ConnectionClosed, OSError):
            outbox.close()
            return


def _channel_options() -> list[tuple[str, int]]:
    return [
        ("grpc.max_receive_message_length", MAX_MESSAGE_BYTES),
        ("grpc.max_send_message_length", MAX_MESSAGE_BYTES),
    ]


def _download(http: str | None, token: str, asset_hash: str) -> bytes:
    """``GET /v1/assets/{hash}`` (blocking)."""
    if http is None:
        raise ValueError("pass http='host:port' to download assets")
    req = urllib.request.Request(
        f"http://{http}/v1/assets/{asset_hash}",
        headers={"Authorization": f"Bearer {token}"},
    )
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.read()
    except urllib.error.HTTPError as e:
        raise RigstreamError(str(e.code), e.read().decode("utf-8", "replace")) from None


def _bake(http: str | None, token: str, request: dict[str, Any]) -> dict[str, Any]:
    """``POST /v1/mocap/bake`` (blocking): the server's answer as a dict."""
    if http is None:
        raise ValueError("pass http='host:port' to bake takes")
    req = urllib.request.Request(
        f"http://{http}/v1/mocap/bake",
        data=json.dumps(request).encode(),
        headers={"Authorization": f"Bearer {token}", "Content-Type": "application/json"},
        method="POST",
    )
    try:
        with urllib.request.urlopen(req, timeout=120) as r:
            return json.loads(r.read())
    except urllib.error.HTTPError as e:
        body = e.read().decode("utf-8", "replace")
        try:
            err = json.loads(body)["error"]
            raise RigstreamError(err.get("status", str(e.code)), err.get("message", body)) from None
        except (ValueError, KeyError, TypeError):
            raise RigstreamError(str(e.code), body) from None


def _bake_request(
    take: str, onto: str | None, filters: Iterable[dict[str, Any]], fmt: str, rate_hz: float | None
) -> dict[str, Any]:
    req: dict[str, Any] = {"take": take, "stack": {"filters": list(filters)}, "format": fmt}
    if onto:
        req["onto"] = onto
    if rate_hz:
        req["rateHz"] = rate_hz
    return req


def _ws_url(http: str | None, scene_id: str) -> str:
    if http is None:
        raise ValueError("pass http='host:port' to use WebSocket streams")
    return f"ws://{http}/v1/scenes/{scene_id}/stream"


def addresses(given: str | Sequence[str] | None) -> list[str]:
    """Several addresses as a list: a sequence, or one string of ``host:port``s with commas
    between them. A gRPC target with a scheme (``ipv4:a:1,b:2``, ``dns:///…``) is one
    address, as gRPC reads it."""
    if given is None:
        return []
    if isinstance(given, str):
        scheme = given.split(":", 1)[0]
        one = "://" in given or scheme in ("ipv4", "ipv6", "dns", "unix", "unix-abstract", "xds")
        items = [given] if one else given.split(",")
    else:
        items = list(given)
    return [a.strip() for a in items if a.strip()]


def _paired_addresses(
    target: str | Sequence[str], http: str | Sequence[str] | None
) -> tuple[list[str], list[str]]:
    """A client's gRPC addresses and, if given, one HTTP address for each."""
    targets, https = addresses(target), addresses(http)
    if not targets:
        raise ValueError("target: give at least one gRPC address (host:port)")
    if https and len(https) != len(targets):
        raise ValueError("http: give one HTTP address per gRPC address, in the same order")
    return targets, https


class Client:
    """A synchronous client. ``target`` is the gRPC address (``host:port``), ``token`` a
    bearer token (``data/admin-token`` of a local server), ``http`` the HTTP address (for
    WebSocket streams and asset downloads).

    Each address may be several (a list, or one string with commas): the edges of a cluster
    (deploy/README.md). The client uses the first; a subscription whose connection fails
    moves to the next (:meth:`next_address`) before it reconnects, so it goes on through
    another edge when one dies. A control call is not sent again by itself (it may have been
    applied); after an ``UnavailableError`` call :meth:`next_address` and retry it, with an
    idempotency key where it has one.

    Control calls return the dataclasses of :mod:`rigstream.results` (each with the
    protobuf message as ``.proto``); :meth:`call` gives the raw answer of any method.
    """

    def __init__(
        self, target: str | Sequence[str], token: str, http: str | Sequence[str] | None = None
    ) -> None:
        self.targets, self.https = _paired_addresses(target, http)
        self.token = token
        self._at = 0
        self._metadata = (("authorization", f"Bearer {token}"),)
        # One channel per address, kept open: moving on does not cancel calls and streams
        # still running on the one before.
        self._channels: dict[int, grpc.Channel] = {}
        self._lock = threading.Lock()
        self._use(0)

    def _use(self, at: int) -> None:
        self._at = at
        self.target = self.targets[at]
        self.http = self.https[at] if self.https else None
        if at not in self._channels:
            self._channels[at] = grpc.insecure_channel(self.target, options=_channel_options())
        self._channel = self._channels[at]
        self._control = control_pb2_grpc.ControlServiceStub(self._channel)
        self._stream = stream_pb2_grpc.StreamServiceStub(self._channel)

    def next_address(self) -> bool:
        """Moves to the next of the addresses given (the first after the last); ``False``
        when there is only one."""
        if len(self.targets) < 2:
            return False
        with self._lock:
            self._use((self._at + 1) % len(self.targets))
        return True

    def close(self) -> None:
        """Closes the channels."""
        for c in self._channels.values():
            c.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def ws_url(self, scene_id: str) -> str:
        """The WebSocket URL of a scene's stream."""
        return _ws_url(self.http, scene_id)

    def call(self, name: str, req: object) -> Any:
        """Any ControlService method by name, answered with the raw protobuf message, e.g.
        ``c.call("ListScenes", control_pb2.ListScenesRequest())``."""
        try:
            return getattr(self._control, name)(req, metadata=self._metadata)
        except grpc.RpcError as e:
            raise from_rpc_error(e) from None

    def _run(self, c: Call[T]) -> T:
        return c.result(self.call(c.method, c.request))

    # Scenes.
    def create_scene(
        self, name: str = "", scenario: str = "", tick_rate_hz: int = 0, idempotency_key: str = ""
    ) -> Scene:
        """Creates a scene from scenario text (docs/scenarios.md; empty: an empty scene)."""
        return self._run(calls.create_scene(name, scenario, tick_rate_hz, idempotency_key))

    def list_scenes(self) -> list[Scene]:
        """The tenant's scenes."""
        return self._run(calls.list_scenes())

    def find_scene(self, name: str) -> Scene:
        """The first of the tenant's scenes called ``name`` (``"demo"``: the one
        ``rigstream serve`` creates); :class:`NotFoundError` listing the scenes if none is."""
        return self._run(calls.find_scene(name))

    def get_scene(self, scene_id: str) -> Scene:
        """One scene."""
        return self._run(calls.get_scene(scene_id))

    def delete_scene(self, scene_id: str) -> Ack:
        """Deletes a scene (its streams close with 4004)."""
        return self._run(calls.delete_scene(scene_id))

    def pause(self, scene_id: str, paused: bool = True) -> Ack:
        """Pauses (or resumes) a scene."""
        return self._run(calls.control_scene(scene_id, pause=paused))

    def step(self, scene_id: str, ticks: int = 1) -> Ack:
        """Advances a paused scene; the ack's ``tick`` is the last tick stepped to."""
        return self._run(calls.control_scene(scene_id, step=ticks))

    def seek(self, scene_id: str, tick: int) -> Ack:
        """Moves a scene to a tick (recomputing it)."""
        return self._run(calls.control_scene(scene_id, seek_tick=tick))

    def set_tick_rate(self, scene_id: str, hz: int) -> Ack:
        """Changes a scene's tick rate."""
        return self._run(calls.control_scene(scene_id, tick_rate_hz=hz))

    def state(self, scene_id: str, tick: int = 0) -> SceneState:
        """A scene's state (digest and every character's pose) at ``tick`` (0: now)."""
        return self._run(calls.state(scene_id, tick))

    # Characters and commands.
    def spawn(
        self,
        scene_id: str,
        asset_hash: str,
        clip: str = "",
        position: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> int:
        """Spawns a character; returns its id."""
        return self._run(calls.spawn(scene_id, asset_hash, clip, position))

    def despawn(self, scene_id: str, character_id: int) -> Ack:
        """Removes a character."""
        return self._run(calls.despawn(scene_id, character_id))

    def send_commands(
        self,
        scene_id: str,
        commands: CommandLike | Iterable[CommandLike],
        at_tick: int = 0,
        idempotency_key: str = "",
    ) -> Ack:
        """Sends controller commands, applied at ``at_tick`` (0: the next tick).

        A command is a ``rigstream.v1.Command`` or a dict in the JSON API's shape
        (``{"characterId": 0, "play": {"clip": "Walk"}}``; snake_case keys work too; see
        :mod:`rigstream.commands`); pass one or a list.
        """
        return self._run(calls.send_commands(scene_id, commands, at_tick, idempotency_key))

    def run_scenario(self, scene_id: str, scenario: str) -> Ack:
        """Replaces a scene's content with a scenario (its clock restarts)."""
        return self._run(calls.run_scenario(scene_id, scenario))

    # Assets.
    def upload_asset(self, name: str, data: bytes, unit_scale: float = 0.0) -> AssetInfo:
        """Uploads a glTF/GLB/BVH file (validated, stored by content hash)."""
        return self._run(calls.upload_asset(name, data, unit_scale))

    def get_asset(self, asset_hash: str) -> AssetInfo:
        """What the server knows of an asset."""
        return self._run(calls.get_asset(asset_hash))

    def list_assets(self) -> list[AssetInfo]:
        """Every asset the tenant may use."""
        return self._run(calls.list_assets())

    def download_asset(self, asset_hash: str) -> bytes:
        """An asset's bytes (HTTP ``GET /v1/assets/{hash}``)."""
        return _download(self.http, self.token, asset_hash)

    def bake_mocap(
        self,
        take: str,
        onto: str | None = None,
        filters: Iterable[dict[str, Any]] = (),
        fmt: str = "bvh",
        rate_hz: float | None = None,
    ) -> dict[str, Any]:
        """Bakes a take (an asset's first clip) into a new asset (HTTP ``POST
        /v1/mocap/bake``, docs/mocap.md): retargeted onto the asset ``onto`` if given, through
        ``filters`` (``{"kind": "foot_lock"}``, ...), as ``fmt`` ``bvh`` or ``glb``. Returns the
        server's answer: ``asset`` (the stored asset's info), ``retarget``, ``frames`` and
        each filter's before/after ``figures``."""
        return _bake(self.http, self.token, _bake_request(take, onto, filters, fmt, rate_hz))

    # Live takes.
    def push_poses(
        self,
        scene_id: str,
        character_id: int,
        rate_hz: float = 120.0,
        filter: live_pb2.LiveFilter | None = None,
        root_joint: str = "",
    ) -> LivePush:
        """Opens a push stream into a character (``LiveService.PushPoses``, control scope):
        samples at ``rate_hz`` through ``filter`` (:func:`rigstream.live.live_filter`; none:
        as pushed), ``root_joint``'s translation carried by each sample (empty: the
        skeleton's first joint). See :class:`rigstream.live.LivePush`."""
        first = push_request(scene_id, character_id, rate_hz, filter, root_joint)
        return LivePush(self._channel, self._metadata, first)

    # Tenants.
    def create_tenant(self, name: str) -> Tenant:
        """Creates a tenant (operator admins)."""
        return self._run(calls.create_tenant(name))

    def create_token(self, tenant_id: str, scope: str = "view") -> Token:
        """Creates a token; ``scope`` is view, control or admin. The secret is shown once."""
        return self._run(calls.create_token(tenant_id, scope))

    def create_ticket(self, scene_id: str) -> Ticket:
        """A single-use WebSocket ticket for a browser."""
        return self._run(calls.create_ticket(scene_id))

    # Streaming.
    def subscribe(
        self,
        scene_id: str,
        *,
        transport: str = "grpc",
        reconnect: bool = True,
        max_reconnects: int = 5,
        view: View | None = None,
        watch: bool = False,
        on_view_rejected: Callable[[ViewRejection], None] | None = None,
        **options: object,
    ) -> Subscription:
        """Subscribes to a scene's poses; options as :func:`subscribe_request`. Returns once
        the server has acknowledged, so no frame of a later tick is missed.

        ``view`` is a first view (docs/viewer-budgets.md); :meth:`Subscription.set_view`
        changes it. Over gRPC a subscription with a view (or ``watch=True``) runs on
        ``StreamService.Watch`` so views can follow; without, on ``Subscribe``.
        ``on_view_rejected`` is called with each view the server refuses."""
        req = subscribe_request(scene_id, view=view, **options)  # type: ignore[arg-type]
        return Subscription(
            self,
            req,
            transport,
            reconnect,
            max_reconnects,
            watch=watch,
            on_view_rejected=on_view_rejected,
            view=view,
        )


class AsyncClient:
    """The asyncio client: the same control calls as :class:`Client`, awaitable and with the
    same results, and :meth:`subscribe` as an async iterator of :class:`Frame` objects."""

    def __init__(
        self, target: str | Sequence[str], token: str, http: str | Sequence[str] | None = None
    ) -> None:
        self.targets, self.https = _paired_addresses(target, http)
        self.token = token
        self._at = 0
        self._metadata = (("authorization", f"Bearer {token}"),)
        self._channels: dict[int, grpc.aio.Channel] = {}
        self._use(0)

    def _use(self, at: int) -> None:
        self._at = at
        self.target = self.targets[at]
        self.http = self.https[at] if self.https else None
        if at not in self._channels:
            self._channels[at] = grpc.aio.insecure_channel(self.target, options=_channel_options())
        self._channel = self._channels[at]
        self._control = control_pb2_grpc.ControlServiceStub(self._channel)
        self._stream = stream_pb2_grpc.StreamServiceStub(self._channel)

    async def next_address(self) -> bool:
        """Moves to the next of the addresses given (as :meth:`Client.next_address`); an
        async subscription is one connection, so after it ends with ``UnavailableError``
        call this and subscribe again."""
        if len(self.targets) < 2:
            return False
        self._use((self._at + 1) % len(self.targets))
        return True

    async def close(self) -> None:
        """Closes the channels."""
        for c in self._channels.values():
            await c.close()

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    def ws_url(self, scene_id: str) -> str:
        """The WebSocket URL of a scene's stream."""
        return _ws_url(self.http, scene_id)

    async def call(self, name: str, req: object) -> Any:
        """Any ControlService method by name, answered with the raw protobuf message, e.g.
        ``await c.call("ListScenes", control_pb2.ListScenesRequest())``."""
        try:
            return await getattr(self._control, name)(req, metadata=self._metadata)
        except grpc.aio.AioRpcError as e:
            raise from_rpc_error(e) from None

    async def _run(self, c: Call[T]) -> T:
        return c.result(await self.call(c.method, c.request))

    # Scenes.
    async def create_scene(
        self, name: str = "", scenario: str = "", tick_rate_hz: int = 0, idempotency_key: str = ""
    ) -> Scene:
        """Creates a scene from scenario text (docs/scenarios.md; empty: an empty scene)."""
        return await self._run(calls.create_scene(name, scenario, tick_rate_hz, idempotency_key))

    async def list_scenes(self) -> list[Scene]:
        """The tenant's scenes."""
        return await self._run(calls.list_scenes())

    async def find_scene(self, name: str) -> Scene:
        """The first of the tenant's scenes called ``name`` (``"demo"``: the one
        ``rigstream serve`` creates); :class:`NotFoundError` listing the scenes if none is."""
        return await self._run(calls.find_scene(name))

    async def get_scene(self, scene_id: str) -> Scene:
        """One scene."""
        return await self._run(calls.get_scene(scene_id))

    async def delete_scene(self, scene_id: str) -> Ack:
        """Deletes a scene (its streams close with 4004)."""
        return await self._run(calls.delete_scene(scene_id))

    async def pause(self, scene_id: str, paused: bool = True) -> Ack:
        """Pauses (or resumes) a scene."""
        return await self._run(calls.control_scene(scene_id, pause=paused))

    async def step(self, scene_id: str, ticks: int = 1) -> Ack:
        """Advances a paused scene; the ack's ``tick`` is the last tick stepped to."""
        return await self._run(calls.control_scene(scene_id, step=ticks))

    async def seek(self, scene_id: str, tick: int) -> Ack:
        """Moves a scene to a tick (recomputing it)."""
        return await self._run(calls.control_scene(scene_id, seek_tick=tick))

    async def set_tick_rate(self, scene_id: str, hz: int) -> Ack:
        """Changes a scene's tick rate."""
        return await self._run(calls.control_scene(scene_id, tick_rate_hz=hz))

    async def state(self, scene_id: str, tick: int = 0) -> SceneState:
        """A scene's state (digest and every character's pose) at ``tick`` (0: now)."""
        return await self._run(calls.state(scene_id, tick))

    # Characters and commands.
    async def spawn(
        self,
        scene_id: str,
        asset_hash: str,
        clip: str = "",
        position: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> int:
        """Spawns a character; returns its id."""
        return await self._run(calls.spawn(scene_id, asset_hash, clip, position))

    async def despawn(self, scene_id: str, character_id: int) -> Ack:
        """Removes a character."""
        return await self._run(calls.despawn(scene_id, character_id))

    async def send_commands(
        self,
        scene_id: str,
        commands: CommandLike | Iterable[CommandLike],
        at_tick: int = 0,
        idempotency_key: str = "",
    ) -> Ack:
        """Sends controller commands, applied at ``at_tick`` (0: the next tick); commands as
        :meth:`Client.send_commands` (messages or dicts, one or a list)."""
        return await self._run(calls.send_commands(scene_id, commands, at_tick, idempotency_key))

    async def run_scenario(self, scene_id: str, scenario: str) -> Ack:
        """Replaces a scene's content with a scenario (its clock restarts)."""
        return await self._run(calls.run_scenario(scene_id, scenario))

    # Assets.
    async def upload_asset(self, name: str, data: bytes, unit_scale: float = 0.0) -> AssetInfo:
        """Uploads a glTF/GLB/BVH file (validated, stored by content hash)."""
        return await self._run(calls.upload_asset(name, data, unit_scale))

    async def get_asset(self, asset_hash: str) -> AssetInfo:
        """What the server knows of an asset."""
        return await self._run(calls.get_asset(asset_hash))

    async def list_assets(self) -> list[AssetInfo]:
        """Every asset the tenant may use."""
        return await self._run(calls.list_assets())

    async def download_asset(self, asset_hash: str) -> bytes:
        """An asset's bytes (HTTP ``GET /v1/assets/{hash}``, in a worker thread)."""
        return await asyncio.to_thread(_download, self.http, self.token, asset_hash)

    async def bake_mocap(
        self,
        take: str,
        onto: str | None = None,
        filters: Iterable[dict[str, Any]] = (),
        fmt: str = "bvh",
        rate_hz: float | None = None,
    ) -> dict[str, Any]:
        """:meth:`Client.bake_mocap`, in a worker thread."""
        request = _bake_request(take, onto, filters, fmt, rate_hz)
        return await asyncio.to_thread(_bake, self.http, self.token, request)

    # Tenants.
    def push_poses(
        self,
        scene_id: str,
        character_id: int,
        rate_hz: float = 120.0,
        filter: live_pb2.LiveFilter | None = None,
        root_joint: str = "",
    ) -> AsyncLivePush:
        """:meth:`Client.push_poses` for asyncio (call it inside the running loop)."""
        first = push_request(scene_id, character_id, rate_hz, filter, root_joint)
        return AsyncLivePush(self._channel, self._metadata, first)

    async def create_tenant(self, name: str) -> Tenant:
        """Creates a tenant (operator admins)."""
        return await self._run(calls.create_tenant(name))

    async def create_token(self, tenant_id: str, scope: str = "view") -> Token:
        """Creates a token; ``scope`` is view, control or admin. The secret is shown once."""
        return await self._run(calls.create_token(tenant_id, scope))

    async def create_ticket(self, scene_id: str) -> Ticket:
        """A single-use WebSocket ticket for a browser."""
        return await self._run(calls.create_ticket(scene_id))

    # Streaming.
    def subscribe(
        self,
        scene_id: str,
        *,
        transport: str = "grpc",
        view: View | None = None,
        watch: bool = False,
        on_view_rejected: Callable[[ViewRejection], None] | None = None,
        **options: object,
    ) -> AsyncSubscription:
        """Streams frames, options as :func:`subscribe_request` (one connection; reconnecting
        is the sync client's job): an :class:`AsyncSubscription`, an async iterator that
        connects on its first read. ``view``, ``watch`` and ``on_view_rejected`` as
        :meth:`Client.subscribe`."""
        req = subscribe_request(scene_id, view=view, **options)  # type: ignore[arg-type]
        return AsyncSubscription(self, req, transport, watch, on_view_rejected, view)


class AsyncSubscription:
    """A pose subscription (asyncio): an async iterator of :class:`Frame` objects on one
    connection, opened at the first read; ``aclose()`` (or ``async with``) ends it. Views as
    on :class:`Subscription`: :meth:`set_view`, :attr:`view_rejections`."""

    def __init__(
        self,
        client: AsyncClient,
        req: stream_pb2.SubscribeRequest,
        transport: str,
        watch: bool,
        on_view_rejected: Callable[[ViewRejection], None] | None,
        view: View | None,
    ) -> None:
        if transport not in ("grpc", "ws"):
            raise ValueError("transport must be 'grpc' or 'ws'")
        self._client, self.transport = client, transport
        self._views = _Views(req, transport, watch)
        self._views.first(view)
        self.decoder = FrameDecoder(on_view_rejected)
        self._outbox: AsyncOutbox | None = None
        self._frames = self._read_frames()

    @property
    def view(self) -> View | None:
        """The newest view set (sent, or waiting for its slot)."""
        return self._views.latest

    @property
    def view_rejections(self) -> deque[ViewRejection]:
        """Views the server refused, oldest first, as read with the frames."""
        return self.decoder.view_rejections

    @property
    def view_pacer(self) -> ViewPacer:
        """The pacer of this subscription's views (``sent`` and ``coalesced`` count them)."""
        return self._views.pacer

    def set_view(
        self,
        view: View | None = None,
        *,
        camera: Camera | None = None,
        budget_bytes_per_s: int | None = None,
    ) -> View:
        """As :meth:`Subscription.set_view` (call it from the event loop's thread)."""
        v = self._views.next(view, camera, budget_bytes_per_s)
        if self._outbox is not None:
            self._outbox.view(v)
        else:
            self._views.pacer.offer(v)
        return v

    def resync(self) -> None:
        """Asks for keyframes of every character (WebSocket, or gRPC on ``Watch``)."""
        if self._outbox is not None:
            self._outbox.resync()

    def __aiter__(self) -> AsyncSubscription:
        return self

    async def __anext__(self) -> Frame:
        return await self._frames.__anext__()

    async def aclose(self) -> None:
        """Ends the subscription and its connection."""
        if self._outbox is not None:
            self._outbox.close()
        await self._frames.aclose()

    async def __aenter__(self) -> AsyncSubscription:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def _read_frames(self) -> AsyncIterator[Frame]:
        c = self._client
        req = self._views.request()
        if self.transport == "grpc" and not self._views.watch:
            call = c._stream.Subscribe(req, metadata=c._metadata)
            async for f in self._grpc_frames(call):
                yield f
            return
        self._outbox = outbox = AsyncOutbox(self._views.pacer)
        if self.transport == "grpc":

            async def requests() -> AsyncIterator[stream_pb2.WatchRequest]:
                yield stream_pb2.WatchRequest(subscribe=req)
                while (m := await outbox.next()) is not None:
                    yield watch_request(m)

            try:
                async for f in self._grpc_frames(c._stream.Watch(requests(), metadata=c._metadata)):
                    yield f
            finally:
                outbox.close()
            return
        async for f in self._ws_frames(req, outbox):
            yield f

    async def _grpc_frames(self, call: Any) -> AsyncIterator[Frame]:
        try:
            async for m in call:
                f = self.decoder.apply(m)
                if f is not None:
                    yield f
        except grpc.aio.AioRpcError as e:
            raise from_rpc_error(e) from None
        finally:
            call.cancel()

    async def _ws_frames(
        self, req: stream_pb2.SubscribeRequest, outbox: AsyncOutbox
    ) -> AsyncIterator[Frame]:
        from websockets.asyncio.client import connect
        from websockets.exceptions import ConnectionClosed

        c = self._client
        async with connect(
            c.ws_url(req.scene_id),
            additional_headers={"Authorization": f"Bearer {c.token}"},
            max_size=MAX_MESSAGE_BYTES,
        ) as ws:
            await ws.send(stream_pb2.ClientMessage(subscribe=req).SerializeToString())

            async def send_all() -> None:
                while (m := await outbox.next()) is not None:
                    try:
                        await ws.send(m.SerializeToString())
                    except (ConnectionClosed, OSError):
                        return

            sender = asyncio.create_task(send_all())
            try:
                async for data in ws:
                    f = self.decoder.apply(stream_pb2.ServerMessage.FromString(data))
                    if f is not None:
                        yield f
            finally:
                outbox.close()
                sender.cancel()
