"""Display-rate poses from a subscription that streams below it: a stream at rate divisor
``d`` carries every ``d``-th tick, and :func:`at_display_rate` fills the ticks between two
received frames by blending them, as the browser viewer does (``clients/web/viewer/
frame_buffer.ts``, ``blendRows``): translations, scales and morph weights lerped, rotations
nlerped on the shortest path and renormalised.

Playback runs :data:`SLOWEST_GAP_TICKS` (6) ticks behind the newest frame: a pose between
two received ones is only known once the later one arrived. Each character is blended from
its own last received pose towards its own next one, looked for up to 6 ticks ahead as the
browser viewer does, so a character that comes at a lower rate than the frames (the
per-character rates a view gets, docs/viewer-budgets.md) is blended on every display tick,
and held only where its next pose is further away than that. A character leaves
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


#: The longest gap between two received poses of one character that is blended across, in
#: ticks: the slowest tier's rate divisor, as the browser viewer's ``SLOWEST_GAP_TICKS``. A
#: longer one is held, and display runs this many ticks behind the newest frame so that a
#: character's next pose within it has arrived.
SLOWEST_GAP_TICKS = 6

#: Each shown character's last received pose and its tick.
_Last = dict[int, tuple[int, CharacterPose]]


def _next_pose(ahead: list[Frame], cid: int, since: int) -> tuple[int, CharacterPose] | None:
    """Character ``cid``'s first pose in the frames ahead, within :data:`SLOWEST_GAP_TICKS` of
    its last one at ``since``; none past a resync, a skip or its removal."""
    for f in ahead:
        if f.tick - since > SLOWEST_GAP_TICKS or f.resynced or f.skipped_ticks != 0:
            return None
        p = f.characters.get(cid)
        if p is not None:
            return f.tick, p
        if cid in f.removed:
            return None
    return None


def _shown(last: _Last, ahead: list[Frame], t: float) -> DisplayFrame:
    """The display tick ``t``: each character blended from its last received pose towards
    its next one (:func:`_next_pose`), held where that is not there."""
    poses = {}
    blended = False
    for cid, (ta, pa) in last.items():
        nxt = _next_pose(ahead, cid, ta)
        s = 0.0 if nxt is None else min((t - ta) / (nxt[0] - ta), 1.0)
        if nxt is not None and s > 0:
            poses[cid] = blend_pose(pa, nxt[1], s)
            blended = True
        else:
            poses[cid] = pa
    return DisplayFrame(t, poses, blended)


def _take(last: _Last, f: Frame) -> None:
    """A received frame's removals and poses into the shown state."""
    for r in f.removed:
        last.pop(r, None)
    last.update((cid, (f.tick, p)) for cid, p in f.characters.items())


def at_display_rate(
    frames: Iterable[Frame], tick_rate: float = 60.0, display_hz: float = 60.0
) -> Iterator[DisplayFrame]:
    """Poses at ``display_hz`` from frames of a scene ticking at ``tick_rate``.

    Yields a :class:`DisplayFrame` every ``tick_rate / display_hz`` ticks from the first frame's
    tick on, each received frame's tick included when it falls on the display grid,
    :data:`SLOWEST_GAP_TICKS` ticks behind the newest frame (the rest when the frames end).
    ``frames`` is a :class:`rigstream.Subscription` or any iterator of frames in tick order.
    """
    if not (tick_rate > 0 and display_hz > 0):
        raise ValueError(f"tick_rate and display_hz must be > 0, got {tick_rate} and {display_hz}")
    step = tick_rate / display_hz
    last: _Last = {}
    ahead: list[Frame] = []
    t: float | None = None
    newest = -1

    def due(until: float) -> Iterator[DisplayFrame]:
        nonlocal t
        while t is not None and t <= until + 1e-9:
            while ahead and ahead[0].tick <= t + 1e-9:
                _take(last, ahead.pop(0))
            yield _shown(last, ahead, t)
            t += step

    for f in frames:
        if f.tick <= newest:
            continue
        newest = f.tick
        ahead.append(f)
        if t is None:
            t = float(f.tick)
        yield from due(newest - SLOWEST_GAP_TICKS)
    yield from due(float(newest))
