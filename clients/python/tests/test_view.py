"""Views without a server: the camera's pose from ``look_at``, the wire messages, the
client's mirror of the server's view checks, the pacer's coalescing and the outboxes that send
what it lets through."""

from __future__ import annotations

import asyncio
import itertools
import math
import threading
import time

import numpy as np
import pytest

import rigstream
from rigstream.client import FrameDecoder, _next_view
from rigstream.outbox import AsyncOutbox, Outbox, watch_request
from rigstream.v1 import stream_pb2
from rigstream.view import VIEW_UPDATES_PER_S


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _rotate(q: tuple[float, float, float, float], v: tuple[float, float, float]) -> np.ndarray:
    x, y, z, w = q
    m = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    return m @ np.array(v)


@pytest.mark.parametrize(
    ("eye", "target"),
    [
        ((0.0, 2.0, 8.0), (0.0, 1.0, 0.0)),
        ((5.0, 1.7, -3.0), (-2.0, 0.5, 4.0)),
        ((0.0, 0.0, -10.0), (0.0, 0.0, 0.0)),  # looking along +z: w near 0
        ((3.0, 40.0, 0.1), (0.0, 0.0, 0.0)),  # nearly straight down
    ],
)
def test_look_at_points_the_cameras_minus_z_at_the_target_with_y_up(eye, target):
    cam = rigstream.Camera.look_at(eye, target, fov=math.radians(50), height=720, width=1280)
    q = cam.orientation
    assert math.isclose(math.hypot(*q), 1.0, rel_tol=1e-12)
    want = np.subtract(target, eye) / np.linalg.norm(np.subtract(target, eye))
    assert np.allclose(_rotate(q, (0, 0, -1)), want, atol=1e-9)
    assert np.allclose(cam.forward(), want, atol=1e-9)
    # The camera's +x stays level (no roll) and its +y points up.
    assert abs(_rotate(q, (1, 0, 0))[1]) < 1e-9
    assert _rotate(q, (0, 1, 0))[1] > 0
    assert cam.position == eye and cam.viewport_height_px == 720
    assert cam.viewport_width_px == 1280 and cam.vfov_rad == math.radians(50)


def test_look_at_refuses_a_target_at_the_eye_and_an_up_along_the_line_of_sight():
    with pytest.raises(ValueError, match="zero-length"):
        rigstream.Camera.look_at((1, 1, 1), (1, 1, 1))
    with pytest.raises(ValueError, match="zero-length"):
        rigstream.Camera.look_at((0, 5, 0), (0, 0, 0), up=(0, 1, 0))


def test_a_view_encodes_as_the_wire_view_in_both_envelopes():
    cam = rigstream.Camera((1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), 1.0, 1080, 1920)
    view = rigstream.View(cam, 250_000)
    m = view.to_proto()
    assert (m.camera.position.x, m.camera.position.y, m.camera.position.z) == (1, 2, 3)
    assert (m.camera.orientation.w, m.camera.vfov_rad) == (1.0, 1.0)
    assert (m.camera.viewport_height_px, m.camera.viewport_width_px) == (1080, 1920)
    assert m.budget_bytes_per_s == 250_000
    ws = stream_pb2.ClientMessage(view=m).SerializeToString()
    assert stream_pb2.ClientMessage.FromString(ws).view == m
    grpc = watch_request(stream_pb2.ClientMessage.FromString(ws))
    assert grpc.WhichOneof("message") == "view" and grpc.view == m
    resync = watch_request(stream_pb2.ClientMessage(resync=stream_pb2.Resync()))
    assert resync.WhichOneof("message") == "resync"
    req = rigstream.subscribe_request("sc_1", view=view)
    assert req.HasField("view") and req.view == m
    assert not rigstream.subscribe_request("sc_1").HasField("view")
    # A NaN goes out as it is: the server is the judge and names the field.
    bad = rigstream.View(rigstream.Camera(position=(math.nan, 0.0, 0.0)), 250_000)
    assert math.isnan(bad.to_proto().camera.position.x)


def test_check_names_the_field_the_server_would_refuse():
    good = rigstream.View(rigstream.Camera.look_at((0, 2, 8), (0, 1, 0)), 250_000)
    assert good.check() is None
    cam = good.camera

    def field(**changes: object) -> str | None:
        budget = changes.pop("budget", good.budget_bytes_per_s)
        c = rigstream.Camera(**{**cam.__dict__, **changes})
        r = rigstream.View(c, budget).check()  # type: ignore[arg-type]
        return None if r is None else r[0]

    assert field(position=(0.0, math.nan, 0.0)) == "camera.position.y"
    assert field(position=(2e6, 0.0, 0.0)) == "camera.position.x"
    assert field(orientation=(0.0, 0.0, math.inf, 1.0)) == "camera.orientation.z"
    assert field(orientation=(0.0, 0.0, 0.0, 0.0)) == "camera.orientation"
    assert field(vfov_rad=0.0) == "camera.vfov_rad"
    assert field(vfov_rad=math.pi) == "camera.vfov_rad"
    assert field(vfov_rad=math.nan) == "camera.vfov_rad"
    assert field(viewport_height_px=0) == "camera.viewport_height_px"
    assert field(viewport_height_px=16_385) == "camera.viewport_height_px"
    assert field(viewport_width_px=0) is None
    assert field(viewport_width_px=20_000) == "camera.viewport_width_px"
    assert field(budget=15_999) == "budget_bytes_per_s"
    assert field(budget=125_000_001) == "budget_bytes_per_s"
    assert field(budget=16_000) is None
    # The server checks in this order and names the first.
    assert field(position=(math.nan, 0.0, 0.0), budget=0) == "camera.position.x"


def test_set_view_changes_the_camera_or_the_budget_of_the_last_view():
    cam = rigstream.Camera.look_at((0, 2, 8), (0, 1, 0))
    with pytest.raises(ValueError, match="needs both"):
        _next_view(None, None, cam, None)
    first = _next_view(None, None, cam, 100_000)
    assert first == rigstream.View(cam, 100_000)
    halved = _next_view(first, None, None, 50_000)
    assert halved == rigstream.View(cam, 50_000)
    turned = rigstream.Camera.look_at((0, 2, 8), (0, 1, 16))
    assert _next_view(halved, None, turned, None) == rigstream.View(turned, 50_000)
    with pytest.raises(ValueError, match="not both"):
        _next_view(first, first, cam, None)


def _views(n: int) -> list[rigstream.View]:
    return [
        rigstream.View(rigstream.Camera.look_at((float(i), 2, 8), (0, 1, 0)), 100_000)
        for i in range(n)
    ]


def test_the_pacer_sends_at_most_ten_a_second_and_the_newest_wins():
    clock = FakeClock()
    pacer = rigstream.ViewPacer(clock=clock)
    a, b, c, d = _views(4)
    assert pacer.offer(a) is a
    clock.t += 0.02
    assert pacer.offer(b) is None
    clock.t += 0.02
    assert pacer.offer(c) is None  # replaces b
    assert pacer.pending() is c and pacer.coalesced == 1
    view, wait = pacer.due()
    assert view is None and wait == pytest.approx(0.06)
    clock.t += 0.06
    view, wait = pacer.due()
    assert view is c and wait is None and pacer.pending() is None
    assert pacer.due() == (None, None)
    clock.t += 0.1
    assert pacer.offer(d) is d
    assert (pacer.sent, pacer.coalesced) == (3, 1)


def test_the_pacer_keeps_any_second_within_the_servers_rate():
    """Views set at 100 a second for 3 s go out at most 10 in any 1 s window (the server's
    bucket of 5 refilled at 10 a second never runs dry), and the last one set goes out."""
    clock = FakeClock()
    pacer = rigstream.ViewPacer(clock=clock)
    views = _views(300)
    sent: list[tuple[float, rigstream.View]] = []
    for v in views:
        now = pacer.offer(v)
        if now is not None:
            sent.append((clock.t, now))
        clock.t += 0.01
        due, _ = pacer.due()
        if due is not None:
            sent.append((clock.t, due))
    clock.t += 0.1
    due, _ = pacer.due()
    if due is not None:
        sent.append((clock.t, due))
    times = [t for t, _ in sent]
    assert sent[-1][1] is views[-1]
    assert all(b - a >= 0.1 - 2e-6 for a, b in itertools.pairwise(times))
    assert 28 <= len(sent) <= 31
    assert pacer.coalesced == len(views) - len(sent)
    # The server's token bucket over the same times: no refusal.
    tokens, last = 5.0, times[0]
    for t in times:
        tokens = min(5.0, tokens + (t - last) * VIEW_UPDATES_PER_S)
        last = t
        assert tokens >= 1.0 - 1e-9
        tokens -= 1


def test_the_outbox_sends_a_burst_as_its_first_and_last_views():
    outbox = Outbox(rigstream.ViewPacer())
    got: list[tuple[float, stream_pb2.ClientMessage]] = []

    def sender() -> None:
        while (m := outbox.next()) is not None:
            got.append((time.monotonic(), m))

    t = threading.Thread(target=sender)
    t.start()
    views = _views(20)
    start = time.monotonic()
    for v in views:
        outbox.view(v)
    outbox.resync()
    time.sleep(0.25)
    outbox.close()
    t.join(timeout=5)
    assert not t.is_alive()
    kinds = [m.WhichOneof("message") for _, m in got]
    assert kinds == ["view", "resync", "view"]
    assert got[0][1].view == views[0].to_proto()
    assert got[2][1].view == views[-1].to_proto()
    assert got[2][0] - start >= 0.1 - 0.005


def test_the_async_outbox_paces_as_the_sync_one():
    async def run() -> list[stream_pb2.ClientMessage]:
        outbox = AsyncOutbox(rigstream.ViewPacer())
        got: list[stream_pb2.ClientMessage] = []

        async def sender() -> None:
            while (m := await outbox.next()) is not None:
                got.append(m)

        task = asyncio.create_task(sender())
        for v in _views(10):
            outbox.view(v)
            await asyncio.sleep(0.001)
        await asyncio.sleep(0.2)
        outbox.close()
        await asyncio.wait_for(task, 5)
        return got

    got = asyncio.run(run())
    views = _views(10)
    assert [m.view for m in got] == [views[0].to_proto(), views[-1].to_proto()]


def test_the_decoder_keeps_refusals_and_calls_back_without_ending_the_stream():
    seen: list[rigstream.ViewRejection] = []
    dec = FrameDecoder(seen.append)
    msg = stream_pb2.ServerMessage(
        view_rejected=stream_pb2.ViewRejected(
            field="camera.position.x", reason="camera.position.x is NaN; send finite metres"
        )
    )
    assert dec.apply(stream_pb2.ServerMessage.FromString(msg.SerializeToString())) is None
    fast = stream_pb2.ServerMessage(
        view_rejected=stream_pb2.ViewRejected(reason="too fast", retry_after_ms=100)
    )
    dec.apply(fast)
    dec.reset()
    assert [r.field for r in dec.view_rejections] == ["camera.position.x", ""]
    assert dec.view_rejections[1].retry_after_ms == 100
    assert seen == list(dec.view_rejections)
    assert seen[0].received_unix_ns > 0
