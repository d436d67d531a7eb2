"""Live takes: poses pushed into a character as they are captured (``LiveService.PushPoses``,
docs/service.md "Live takes"). :meth:`rigstream.Client.push_poses` opens a :class:`LivePush`;
each :meth:`LivePush.send` is one sample (every joint's local rotation, in the character's
skeleton order, and the root's translation), numbered and stamped here. The server filters
the samples causally, journals them and streams the character like any other; frames carry
the sample each live character shows (:attr:`rigstream.Frame.live`).

:func:`bvh_poses` reads a BVH file (with the ``bvh`` package, the ``[bvh]`` extra) into
samples for a skeleton, so a recorded take can be streamed as if it were live.
"""

from __future__ import annotations

import asyncio
import contextlib
import queue
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import grpc
import numpy as np

from rigstream.errors import from_rpc_error
from rigstream.v1 import live_pb2, live_pb2_grpc

#: The most samples one push message carries (the server's limit).
MAX_SAMPLES_PER_MESSAGE = 16


@dataclass(frozen=True)
class LivePose:
    """One sample: ``rotations`` (joints x 4, x y z w, skeleton order) and the root joint's
    local ``root_translation`` (3 values; ``None``: it keeps the last one)."""

    rotations: np.ndarray
    root_translation: np.ndarray | None = None


@dataclass(frozen=True)
class PushResult:
    """What a push stream recorded: samples accepted, the last one's number, the tick it
    applies at and the last journal row."""

    samples: int
    last_sequence: int
    last_tick: int
    journal_seq: int


def live_filter(kind: str | None = None, **params: float) -> live_pb2.LiveFilter:
    """The causal filter of a push: ``None`` (samples as pushed), ``"butterworth"``
    (``cutoff_hz``, ``order`` 2 or 4) or ``"one_euro"`` (``min_cutoff_hz``, ``beta``)."""
    if kind is None:
        return live_pb2.LiveFilter()
    if kind == "butterworth":
        return live_pb2.LiveFilter(butterworth=live_pb2.LiveButterworth(**params))  # type: ignore[arg-type]
    if kind == "one_euro":
        return live_pb2.LiveFilter(one_euro=live_pb2.LiveOneEuro(**params))
    raise ValueError(f"unknown live filter {kind!r}: use butterworth, one_euro or None")


def sample_message(sequence: int, pose: LivePose, sent_unix_ns: int) -> live_pb2.LiveSample:
    """The wire form of one sample."""
    rot = np.asarray(pose.rotations, dtype=np.float32).reshape(-1)
    root = (
        []
        if pose.root_translation is None
        else np.asarray(pose.root_translation, dtype=np.float32).reshape(3).tolist()
    )
    return live_pb2.LiveSample(
        sequence=sequence,
        rotations=rot.tolist(),
        root_translation=root,
        sent_unix_ns=sent_unix_ns,
    )


_END = object()


class LivePush:
    """An open push stream into one character. :meth:`send` queues a sample (numbered from
    ``first_sequence`` up); the stream runs on its own thread. The first refusal ends the
    stream: the next :meth:`send` (or :meth:`close`) raises it as a
    :class:`rigstream.RigstreamError`, and every sample before it stays recorded. Use it as
    a context manager, or call :meth:`close` for the :class:`PushResult`."""

    def __init__(
        self,
        channel: grpc.Channel,
        metadata: tuple[tuple[str, str], ...],
        first: live_pb2.PushPosesRequest,
        first_sequence: int = 1,
    ) -> None:
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=256)
        self._queue.put(first)
        self.sequence = first_sequence - 1
        self._result: PushResult | None = None
        self._error: BaseException | None = None
        self._call: grpc.Future | None = None
        stub = live_pb2_grpc.LiveServiceStub(channel)
        self._thread = threading.Thread(
            target=self._run, args=(stub, metadata), name="rigstream-push", daemon=True
        )
        self._thread.start()

    def _requests(self) -> Iterator[live_pb2.PushPosesRequest]:
        while True:
            m = self._queue.get()
            if m is _END:
                return
            yield m

    def _run(self, stub: live_pb2_grpc.LiveServiceStub, metadata: Any) -> None:
        try:
            self._call = stub.PushPoses.future(self._requests(), metadata=metadata)
            r = self._call.result()
            self._result = PushResult(r.samples, r.last_sequence, r.last_tick, r.journal_seq)
        except grpc.RpcError as e:
            self._error = from_rpc_error(e)
        except BaseException as e:  # the stream's thread must report, not vanish
            self._error = e

    def _raise_if_ended(self) -> None:
        # Alive first: a thread that ends between the two checks has set its error.
        alive = self._thread.is_alive()
        if self._error is not None:
            raise self._error
        if not alive:
            raise RuntimeError("the push stream has ended")

    def _put(self, m: Any, timeout: float = 30.0) -> None:
        """Queues ``m``, waiting while the queue is full, unless the stream ends meanwhile;
        a server that reads nothing for ``timeout`` seconds gets the call cancelled."""
        deadline = time.monotonic() + timeout
        while True:
            self._raise_if_ended()
            try:
                self._queue.put(m, timeout=0.1)
                return
            except queue.Full:
                if time.monotonic() > deadline:
                    self._cancel()
                    raise TimeoutError("the server took no sample for 30 s") from None

    def _cancel(self) -> None:
        """Ends the call now (its thread stops), whatever it was doing."""
        if self._call is not None:
            self._call.cancel()

    def _end_requests(self) -> None:
        """Lets the request iterator finish, even when the call has ended: gRPC's thread
        reading it would otherwise wait on the queue for ever."""
        with contextlib.suppress(queue.Full):
            self._queue.put_nowait(_END)

    def send(self, *poses: LivePose) -> int:
        """Sends samples in one message (1 to :data:`MAX_SAMPLES_PER_MESSAGE`), stamped with
        the time now; returns the last one's number."""
        if not 1 <= len(poses) <= MAX_SAMPLES_PER_MESSAGE:
            raise ValueError(f"send 1 to {MAX_SAMPLES_PER_MESSAGE} poses in one message")
        self._raise_if_ended()
        now = time.time_ns()
        samples = []
        for p in poses:
            self.sequence += 1
            samples.append(sample_message(self.sequence, p, now))
        self._put(live_pb2.PushPosesRequest(samples=samples))
        return self.sequence

    def close(self, timeout: float = 30.0, end_take: bool = False) -> PushResult:
        """Ends the stream and waits for what it recorded. With ``end_take`` the character
        goes back to its controller; without, it holds the last pose."""
        if self._thread.is_alive():
            if end_take:
                with contextlib.suppress(Exception):
                    self._put(live_pb2.PushPosesRequest(end=True), timeout)
            with contextlib.suppress(Exception):
                self._put(_END, timeout)
            self._thread.join(timeout)
            if self._thread.is_alive():
                self._cancel()
                self._thread.join(5.0)
        self._end_requests()
        if self._error is not None:
            raise self._error
        if self._result is None:
            raise TimeoutError("the push stream did not end in time")
        return self._result

    def __enter__(self) -> LivePush:
        return self

    def __exit__(self, *exc: object) -> None:
        if exc[0] is None:
            self.close()
            return
        self._cancel()
        self._end_requests()
        self._thread.join(5.0)


class AsyncLivePush:
    """:class:`LivePush` for the asyncio client: ``await push.send(pose)``,
    ``await push.close()``, ``async with``."""

    def __init__(
        self,
        channel: grpc.aio.Channel,
        metadata: tuple[tuple[str, str], ...],
        first: live_pb2.PushPosesRequest,
        first_sequence: int = 1,
    ) -> None:
        self._queue: asyncio.Queue[Any] = asyncio.Queue(maxsize=256)
        self._queue.put_nowait(first)
        self.sequence = first_sequence - 1
        self._result: PushResult | None = None
        self._error: BaseException | None = None
        stub = live_pb2_grpc.LiveServiceStub(channel)
        self._task = asyncio.ensure_future(self._run(stub, metadata))

    async def _requests(self) -> Any:
        while True:
            m = await self._queue.get()
            if m is _END:
                return
            yield m

    async def _run(self, stub: live_pb2_grpc.LiveServiceStub, metadata: Any) -> None:
        try:
            r = await stub.PushPoses(self._requests(), metadata=metadata)
            self._result = PushResult(r.samples, r.last_sequence, r.last_tick, r.journal_seq)
        except grpc.aio.AioRpcError as e:
            self._error = from_rpc_error(e)
        except Exception as e:  # the task must report, not vanish
            self._error = e

    async def _put(self, m: Any) -> None:
        """Queues ``m``, waiting while the queue is full, unless the stream ends meanwhile."""
        while True:
            done = self._task.done()
            if self._error is not None:
                raise self._error
            if done:
                raise RuntimeError("the push stream has ended")
            try:
                await asyncio.wait_for(self._queue.put(m), timeout=0.1)
                return
            except TimeoutError:
                continue

    async def send(self, *poses: LivePose) -> int:
        """Sends samples in one message, stamped now; returns the last one's number."""
        if not 1 <= len(poses) <= MAX_SAMPLES_PER_MESSAGE:
            raise ValueError(f"send 1 to {MAX_SAMPLES_PER_MESSAGE} poses in one message")
        now = time.time_ns()
        samples = []
        for p in poses:
            self.sequence += 1
            samples.append(sample_message(self.sequence, p, now))
        await self._put(live_pb2.PushPosesRequest(samples=samples))
        return self.sequence

    async def close(self, end_take: bool = False) -> PushResult:
        """Ends the stream and waits for what it recorded (``end_take``: as
        :meth:`LivePush.close`)."""
        if not self._task.done():
            if end_take:
                with contextlib.suppress(Exception):
                    await self._put(live_pb2.PushPosesRequest(end=True))
            with contextlib.suppress(Exception):
                await self._put(_END)
        await self._task
        if self._error is not None:
            raise self._error
        assert self._result is not None
        return self._result

    async def __aenter__(self) -> AsyncLivePush:
        return self

    async def __aexit__(self, *exc: object) -> None:
        if exc[0] is None:
            await self.close()
        else:
            self._task.cancel()


def push_request(
    scene_id: str,
    character_id: int,
    rate_hz: float,
    filter: live_pb2.LiveFilter | None = None,
    root_joint: str = "",
) -> live_pb2.PushPosesRequest:
    """A push stream's first message: the character, and how its samples are read."""
    return live_pb2.PushPosesRequest(
        scene_id=scene_id,
        character_id=character_id,
        start=live_pb2.LiveStart(
            rate_hz=rate_hz, filter=filter or live_pb2.LiveFilter(), root_joint=root_joint
        ),
    )


def _axis_matrix(axis: str, degrees: np.ndarray) -> np.ndarray:
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    m = np.zeros((len(a), 3, 3))
    i, j = {"X": (1, 2), "Y": (2, 0), "Z": (0, 1)}[axis]
    k = 3 - i - j
    m[:, k, k] = 1.0
    m[:, i, i], m[:, i, j], m[:, j, i], m[:, j, j] = c, -s, s, c
    return m


def quaternions(m: np.ndarray) -> np.ndarray:
    """Rotation matrices (n x 3 x 3) as unit quaternions (n x 4, x y z w)."""
    # Shepperd's method through the symmetric 4 x 4 matrix's largest eigenvector.
    k = np.zeros((len(m), 4, 4))
    k[:, 0, 0] = m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2]
    k[:, 1, 1] = m[:, 1, 1] - m[:, 0, 0] - m[:, 2, 2]
    k[:, 2, 2] = m[:, 2, 2] - m[:, 0, 0] - m[:, 1, 1]
    k[:, 3, 3] = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    k[:, 0, 1] = k[:, 1, 0] = m[:, 1, 0] + m[:, 0, 1]
    k[:, 0, 2] = k[:, 2, 0] = m[:, 2, 0] + m[:, 0, 2]
    k[:, 1, 2] = k[:, 2, 1] = m[:, 2, 1] + m[:, 1, 2]
    k[:, 0, 3] = k[:, 3, 0] = m[:, 2, 1] - m[:, 1, 2]
    k[:, 1, 3] = k[:, 3, 1] = m[:, 0, 2] - m[:, 2, 0]
    k[:, 2, 3] = k[:, 3, 2] = m[:, 1, 0] - m[:, 0, 1]
    _, vectors = np.linalg.eigh(k / 3.0)
    q = vectors[:, :, -1]
    return q * np.where(q[:, 3:4] < 0, -1.0, 1.0)


def bvh_poses(
    path: str | Path, joint_names: Sequence[str], unit_scale: float = 1.0
) -> tuple[float, list[LivePose]]:
    """A BVH file's frames as samples for a skeleton whose joints are ``joint_names`` (in
    its order; the server's import of the same file names End Sites ``<parent>_EndSite``,
    which keep their rest rotation), and the file's frame rate. Rotation channels compose in
    their listed order; the root's position channels, times ``unit_scale``, are its
    translation. Needs the ``bvh`` package (``pip install rigstream[bvh]``)."""
    try:
        from bvh import Bvh
    except ImportError as e:  # pragma: no cover - the extra is missing
        raise ImportError("bvh_poses needs the bvh package: pip install 'rigstream[bvh]'") from e
    mocap = Bvh(Path(path).read_text())
    frames = np.array(mocap.frames, dtype=np.float64)
    rotations = np.zeros((len(frames), len(joint_names), 4))
    rotations[:, :, 3] = 1.0
    root_translation = None
    column = 0
    for name in mocap.get_joints_names():
        channels = mocap.joint_channels(name)
        values = frames[:, column : column + len(channels)]
        column += len(channels)
        if name not in joint_names:
            raise ValueError(f"the BVH joint {name!r} is not in the skeleton's joints")
        m = np.broadcast_to(np.eye(3), (len(frames), 3, 3)).copy()
        position = np.array(mocap.joint_offset(name), dtype=np.float64) * np.ones((len(frames), 3))
        moved = False
        for i, ch in enumerate(channels):
            if ch.endswith("position"):
                position[:, "XYZ".index(ch[0])] = values[:, i]
                moved = True
            else:
                m = m @ _axis_matrix(ch[0], values[:, i])
        rotations[:, joint_names.index(name)] = quaternions(m)
        if moved and root_translation is None:
            root_translation = position * unit_scale
    poses = [
        LivePose(
            rotations[f].astype(np.float32),
            None if root_translation is None else root_translation[f].astype(np.float32),
        )
        for f in range(len(frames))
    ]
    return 1.0 / mocap.frame_time, poses
