"""A subscription's frames stacked into numpy arrays, frame-major: :func:`collect` (any
iterable of :class:`rigstream.Frame`, e.g. a :class:`rigstream.Subscription`) and
:func:`collect_async` (``AsyncClient.subscribe``'s async iterator) read ``n`` frames into a
:class:`FrameArrays`.

Poses keep ``poses.py``'s transform rows, so ``local[cid]`` is ``(n, joints, 10)`` like a
decoded ``.rgst`` file's ``Stream.local``: ``[..., 0:3]`` translation, ``[..., 3:7]``
rotation quaternion xyzw, ``[..., 7:10]`` scale. A character absent from a frame (spawned
later, removed earlier, outside the interest region) has NaN rows there and ``False`` in
``present[cid]``: frame ``i`` of every array is tick ``ticks[i]``.
"""

from __future__ import annotations

from collections.abc import AsyncIterable, Iterable
from dataclasses import dataclass, field

import numpy as np

from rigstream.client import Event, Frame
from rigstream.errors import UnavailableError
from rigstream.poses import Skeleton


@dataclass(eq=False)
class FrameArrays:
    """``n`` frames of a subscription, each array's first axis the frame.

    Keyed by character id: every character seen in any of the frames.
    """

    #: Each frame's tick, ``(n,)`` int64, increasing (gaps where the server skipped ticks).
    ticks: np.ndarray
    #: Each frame's simulation time in seconds, ``(n,)`` float64.
    sim_time_s: np.ndarray
    #: Local joint transforms, ``(n, joints, 10)`` float32; NaN where absent.
    local: dict[int, np.ndarray]
    #: World transforms, ``(n, 10)`` float32; NaN where absent.
    world: dict[int, np.ndarray]
    #: Morph weights, ``(n, morph targets)`` float32; NaN where absent.
    morph: dict[int, np.ndarray]
    #: Whether the character is in each frame, ``(n,)`` bool.
    present: dict[int, np.ndarray]
    #: Each character's skeleton (joint names, parents, rest pose, skins).
    skeletons: dict[int, Skeleton]
    #: The frames' controller events, in order (subscriptions made with ``events=True``).
    events: list[Event] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.ticks)

    @property
    def character_ids(self) -> list[int]:
        """The characters seen, in ascending id order."""
        return sorted(self.local)

    @staticmethod
    def from_frames(frames: list[Frame]) -> FrameArrays:
        """Stacks frames (in the order given)."""
        n = len(frames)
        out = FrameArrays(
            ticks=np.array([f.tick for f in frames], dtype=np.int64),
            sim_time_s=np.array([f.sim_time_s for f in frames], dtype=np.float64),
            local={},
            world={},
            morph={},
            present={},
            skeletons={},
            events=[e for f in frames for e in f.events],
        )
        for i, f in enumerate(frames):
            for cid, pose in f.characters.items():
                if cid not in out.local:
                    out.skeletons[cid] = pose.skeleton
                    out.local[cid] = np.full((n, *pose.local.shape), np.nan, np.float32)
                    out.world[cid] = np.full((n, 10), np.nan, np.float32)
                    out.morph[cid] = np.full((n, len(pose.morph)), np.nan, np.float32)
                    out.present[cid] = np.zeros(n, dtype=bool)
                out.local[cid][i] = pose.local
                out.world[cid][i] = pose.world
                out.morph[cid][i] = pose.morph
                out.present[cid][i] = True
        return out


def collect(frames: Iterable[Frame], n: int) -> FrameArrays:
    """Reads ``n`` frames into a :class:`FrameArrays`.

    ``frames`` is a :class:`rigstream.Subscription` or any iterator of frames; pass the same
    iterator (``it = iter(sub)``) to collect several runs back to back without losing frames
    between them. Raises :class:`rigstream.UnavailableError` when the frames end before ``n``.
    """
    got: list[Frame] = []
    if n > 0:
        for f in frames:
            got.append(f)
            if len(got) == n:
                break
    return _stacked(got, n)


async def collect_async(frames: AsyncIterable[Frame], n: int) -> FrameArrays:
    """:func:`collect` for an async iterator of frames (``AsyncClient.subscribe``); the
    iterator is left open."""
    got: list[Frame] = []
    if n > 0:
        async for f in frames:
            got.append(f)
            if len(got) == n:
                break
    return _stacked(got, n)


def _stacked(got: list[Frame], n: int) -> FrameArrays:
    if len(got) < n:
        raise UnavailableError("UNAVAILABLE", f"the frames ended after {len(got)} of {n}")
    return FrameArrays.from_frames(got)
