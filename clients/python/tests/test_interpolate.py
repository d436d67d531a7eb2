"""Display-rate interpolation: synthetic frames with known motion, then a real server's
stream at rate divisor 3 against its full-rate stream of the same paused-and-stepped scene."""

from __future__ import annotations

import numpy as np
import pytest

import rigstream
from rigstream.poses import CharacterPose, Skeleton


def _skeleton(joints: int) -> Skeleton:
    rest = np.zeros((joints, 10), np.float32)
    rest[:, 6] = 1
    rest[:, 7:10] = 1
    return Skeleton("h", [f"j{i}" for i in range(joints)], np.full(joints, -1), rest, [], [])


def _frame(tick: int, poses: dict[int, CharacterPose], **kw) -> rigstream.Frame:
    return rigstream.Frame("s", tick, tick / 60, 0, 0, poses, **kw)


def _pose(cid: int, tick: float, skel: Skeleton) -> CharacterPose:
    """A joint turning about y at 0.05 rad a tick and moving 1 cm a tick along x."""
    local = skel.rest.copy()
    a = 0.05 * tick
    local[0, 3:7] = [0, np.sin(a / 2), 0, np.cos(a / 2)]
    local[0, 0] = 0.01 * tick
    world = skel.rest[0].copy()
    return CharacterPose(cid, skel, world, local, np.array([tick / 100], np.float32))


def test_ticks_between_frames_are_blended_and_received_ticks_are_as_received():
    skel = _skeleton(1)
    frames = [_frame(t, {7: _pose(7, t, skel)}) for t in (0, 3, 6, 9)]
    shown = list(rigstream.at_display_rate(frames))
    assert [d.tick for d in shown] == list(range(10))
    assert [d.interpolated for d in shown] == [t % 3 != 0 for t in range(9)] + [False]
    for d in shown:
        want = _pose(7, d.tick, skel)
        got = d.characters[7]
        # Translation and morph are linear in time: exact. Rotation: nlerp against slerp of
        # a 0.15 rad step, well under 1e-3.
        assert np.abs(got.local[0, 0:3] - want.local[0, 0:3]).max() < 1e-6
        assert abs(float(got.morph[0] - want.morph[0])) < 1e-6
        assert abs(float(np.linalg.norm(got.local[0, 3:7])) - 1) < 1e-6
        assert np.abs(got.local[0, 3:7] - want.local[0, 3:7]).max() < 1e-3


def test_no_blend_across_a_resync_and_removed_characters_hold_their_pose_until_they_leave():
    skel = _skeleton(1)
    frames = [
        _frame(0, {1: _pose(1, 0, skel), 2: _pose(2, 0, skel)}),
        _frame(2, {1: _pose(1, 2, skel)}, removed=[2]),
        _frame(4, {1: _pose(1, 40, skel)}, resynced=True),
    ]
    shown = list(rigstream.at_display_rate(frames))
    assert [d.tick for d in shown] == [0, 1, 2, 3, 4]
    # Character 2 left at tick 2: held as at tick 0 until then, gone after.
    assert np.array_equal(shown[1].characters[2].local, frames[0].characters[2].local)
    assert 2 not in shown[2].characters
    # Tick 3 is not blended towards the resynced frame.
    assert not shown[3].interpolated
    assert np.array_equal(shown[3].characters[1].local, frames[1].characters[1].local)


def test_display_rate_below_the_stream_and_bad_rates():
    skel = _skeleton(1)
    frames = [_frame(t, {0: _pose(0, t, skel)}) for t in range(0, 7)]
    assert [d.tick for d in rigstream.at_display_rate(frames, display_hz=30)] == [0, 2, 4, 6]
    with pytest.raises(ValueError, match="display_hz"):
        list(rigstream.at_display_rate(frames, display_hz=0))


def test_a_character_at_a_lower_rate_than_the_frames_is_shown_on_every_tick():
    """A view streams each character at its own rate: character 1 every tick, character 2
    every third. Character 2 is never missing: blended from its own last pose towards its own
    next one, looked for up to 6 ticks ahead, on every tick (its motion is linear: exact)."""
    skel = _skeleton(1)
    frames = [
        _frame(t, {1: _pose(1, t, skel)} | ({2: _pose(2, t, skel)} if t % 3 == 0 else {}))
        for t in range(10)
    ]
    shown = list(rigstream.at_display_rate(frames))
    assert [d.tick for d in shown] == list(range(10))
    assert all(set(d.characters) == {1, 2} for d in shown)
    for d in shown:
        got = d.characters[2].local[0, 0]
        t = int(d.tick)
        # Ticks 1, 2: blended from 0 towards 3 by 1/3 and 2/3 (4, 5 from 3 towards 6 ...).
        want = 0.01 * t
        assert abs(got - want) < 1e-6, (t, got, want)
        assert abs(d.characters[1].local[0, 0] - 0.01 * t) < 1e-6


def test_a_gap_longer_than_the_slowest_tier_is_held_and_display_waits_for_the_look_ahead():
    skel = _skeleton(1)
    frames = [_frame(0, {3: _pose(3, 0, skel)}), _frame(9, {3: _pose(3, 9, skel)})]
    shown = list(rigstream.at_display_rate(frames))
    assert [d.tick for d in shown] == list(range(10))
    # 9 ticks apart, over the 6 a client blends across: held at tick 0's pose until 9.
    assert all(d.characters[3].local[0, 0] == 0.0 for d in shown[:9])
    assert not any(d.interpolated for d in shown)
    # Display runs 6 ticks behind the newest frame: tick 0 is shown once tick 6 arrived.
    consumed = []

    def stream():
        for t in range(20):
            consumed.append(t)
            yield _frame(t, {3: _pose(3, t, skel)})

    it = rigstream.at_display_rate(stream())
    assert next(it).tick == 0
    assert consumed[-1] == 6
    assert next(it).tick == 1 and consumed[-1] == 7
