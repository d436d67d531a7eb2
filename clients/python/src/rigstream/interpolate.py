"""Display-rate poses from a subscription that streams below it: a stream at rate divisor
``d`` carries every ``d``-th tick, and :func:`at_display_rate` fills the ticks between two
received frames by blending them, as the browser viewer does (``clients/web/viewer/
frame_buffer.ts``, ``blendRows``): translations, scales and morph weights lerped, rotations
nlerped on the shortest path and renormalised.

Playback is one received frame behind the newest: the poses between frames ``a`` and ``b``
are only known once ``b`` arrived. Each character is blended from its own last received
pose, so a character that comes at a lower rate than the frame's (the per-character rates a
view gets, docs/viewer-budgets.md) is shown on every display tick: blended towards ``b``
where ``b`` carries it, held where its next pose has not arrived yet. A character leaves
when a frame lists it as removed (despawned, gone from the interest region or from the
view): shown as it last was until that frame's tick, gone from it on; one that first appears
in ``b`` appears at ``b``'s tick. Frames after a resync, a skip or a skeleton change are not
blended across.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from rigstream.client import Frame
from rigstream.poses import CharacterPose


@dataclass
class DisplayFrame:
    """The poses shown at one display tick."""

    #: The display tick: a scene tick, fractional between received frames.
    tick: float
    #: Each shown character's pose at ``tick``.
    characters: dict[int, CharacterPose]
    #: Whether the poses were blended between two received frames (``False``: as received).
    interpolated: bool


def blend_rows(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    """Transform rows ``(..., 10)`` (translation xyz, rotation xyzw, scale xyz) blended by ``s``:
    translation and scale lerped, the rotation nlerped on the shortest path."""
    a64 = a.astype(np.float64)
    b64 = b.astype(np.float64)
    out = a64 + (b64 - a64) * s
    qa, qb = a64[..., 3:7], b64[..., 3:7]
    sign = np.where(np.sum(qa * qb, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    q = qa * (1 - s) + sign * qb * s
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    out[..., 3:7] = q / np.where(norm > 0, norm, 1.0)
    return out.astype(np.float32)


def blend_pose(a: CharacterPose, b: CharacterPose, s: float) -> CharacterPose:
    """``a`` blended towards ``b`` by ``s`` in ``[0, 1]`` (``a`` itself when shapes differ)."""
    if a.local.shape != b.local.shape or a.morph.shape != b.morph.shape:
        return a
    morph = (a.morph + (b.morph - a.morph) * np.float32(s)).astype(np.float32)
    world = blend_rows(a.world, b.world, s)
    return CharacterPose(a.character_id, a.skeleton, world, blend_rows(a.local, b.local, s), morph)


def _blendable(a: Frame, b: Frame) -> bool:
    return b.tick > a.tick and not b.resynced and b.skipped_ticks == 0


#: Each shown character's last received pose and its tick.
_Last = dict[int, tuple[int, CharacterPose]]


def _between(
    last: _Last, b: Frame, blend: bool, step: float, start: float
) -> Iterator[DisplayFrame]:
    """Display ticks ``start, start + step, …`` before ``b.tick``: each character blended
    from its last received pose towards its pose in ``b``, or held where ``b`` lacks it."""
    t = start
    while t < b.tick - 1e-9:
        poses = {}
        blended = False
        for cid, (ta, pa) in last.items():
            pb = b.characters.get(cid)
            s = (t - ta) / (b.tick - ta)
            if blend and pb is not None and s > 0:
                poses[cid] = blend_pose(pa, pb, s)
                blended = True
            else:
                poses[cid] = pa
        yield DisplayFrame(t, poses, blended)
        t += step


def at_display_rate(
    frames: Iterable[Frame], tick_rate: float = 60.0, display_hz: float = 60.0
) -> Iterator[DisplayFrame]:
    """Poses at ``display_hz`` from frames of a scene ticking at ``tick_rate``.

    Yields a :class:`DisplayFrame` every ``tick_rate / display_hz`` ticks from the first frame's
    tick on, each received frame's tick included when it falls on the display grid, one
    received frame behind (the last frame's own poses are yielded when the frames end).
    ``frames`` is a :class:`rigstream.Subscription` or any iterator of frames in tick order.
    """
    if not (tick_rate > 0 and display_hz > 0):
        raise ValueError(f"tick_rate and display_hz must be > 0, got {tick_rate} and {display_hz}")
    step = tick_rate / display_hz
    prev: Frame | None = None
    last: _Last = {}
    t = 0.0
    for f in frames:
        if prev is not None and f.tick <= prev.tick:
            continue
        if prev is None:
            t = float(f.tick)
        else:
            for shown in _between(last, f, _blendable(prev, f), step, t):
                yield shown
                t = shown.tick + step
        for r in f.removed:
            last.pop(r, None)
        last.update((cid, (f.tick, p)) for cid, p in f.characters.items())
        prev = f
    if prev is not None and t <= prev.tick + 1e-9:
        yield DisplayFrame(float(prev.tick), {cid: p for cid, (_, p) in last.items()}, False)
