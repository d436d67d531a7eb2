"""A second ``CharacterAdded`` for a known id replaces its decoder: the server sends one at a
tier change (docs/viewer-budgets.md), with the new chain's layout, and the new chain's
keyframe must decode with that layout. The layouts and frames are two shared test vectors of
one skeleton (tests/vectors/: CMU 02_01 in the exact and preview profiles)."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from rigstream.client import FrameDecoder
from rigstream.codec import decode_stream, read_stream
from rigstream.v1 import skeleton_pb2, stream_pb2, types_pb2

VECTORS = Path(__file__).resolve().parents[3] / "tests" / "vectors"
CHARACTER = 7


def layout_bytes(data: bytes) -> bytes:
    """The serialised layout inside a stream file (after the magic, version, rate and the
    joint and morph names), as ``SkeletonDescription.codec_layout`` carries it."""
    o = 4 + 1 + 4
    for _ in range(2):
        (count,) = struct.unpack_from("<H", data, o)
        o += 2
        for _ in range(count):
            (n,) = struct.unpack_from("<H", data, o)
            o += 2 + n
    (n,) = struct.unpack_from("<I", data, o)
    return data[o + 4 : o + 4 + n]


def added(data: bytes) -> stream_pb2.ServerMessage:
    """``CharacterAdded`` for the stream's character: its joints (rest at the layout's
    defaults) and its layout."""
    _, names, _, layout, _ = read_stream(data)
    joints = []
    for name, node in zip(names, layout.nodes[1:], strict=True):
        t = node.default
        joints.append(
            skeleton_pb2.Joint(
                name=name,
                parent=-1 if node.parent == 0 else node.parent - 1,
                rest=types_pb2.Transform(
                    translation=types_pb2.Vec3(x=t[0], y=t[1], z=t[2]),
                    rotation=types_pb2.Quat(x=t[3], y=t[4], z=t[5], w=t[6]),
                    scale=types_pb2.Vec3(x=t[7], y=t[8], z=t[9]),
                ),
            )
        )
    sk = skeleton_pb2.SkeletonDescription(joints=joints, codec_layout=layout_bytes(data))
    return stream_pb2.ServerMessage(
        character_added=stream_pb2.CharacterAdded(character_id=CHARACTER, skeleton=sk)
    )


def frame(tick: int, payload: bytes) -> stream_pb2.ServerMessage:
    return stream_pb2.ServerMessage(
        frame=stream_pb2.Frame(
            tick=tick,
            characters=[stream_pb2.CharacterFrame(character_id=CHARACTER, payload=payload)],
        )
    )


def test_a_second_character_added_replaces_the_decoder_and_its_keyframe_decodes() -> None:
    exact = (VECTORS / "cmu_02_01_walk_exact_60.rgst").read_bytes()
    preview = (VECTORS / "cmu_02_01_walk_preview_30.rgst").read_bytes()
    assert layout_bytes(exact) != layout_bytes(preview), "two different layouts"
    d = FrameDecoder()
    d.apply(added(exact))
    frames = read_stream(exact)[4]
    for tick, payload in frames[:3]:
        assert d.apply(frame(tick, payload)) is not None
    # The tier change: the new chain's layout, then its keyframe at the next tick.
    d.apply(added(preview))
    tick0, key = read_stream(preview)[4][0]
    tick = frames[2][0] + 1
    assert tick0 <= tick
    f = d.apply(frame(tick, key))
    assert f is not None
    pose = f.characters[CHARACTER]
    want = decode_stream(preview)
    # The keyframe holds the preview stream's first pose, to the bit.
    np.testing.assert_array_equal(pose.world.view(np.uint32), want.world[0].view(np.uint32))
    np.testing.assert_array_equal(pose.local.view(np.uint32), want.local[0].view(np.uint32))


def test_a_character_added_naming_a_skeleton_sent_before_uses_it() -> None:
    """A stream sends each skeleton in full once with its ``skeleton_id``; later characters of
    it carry only the id (and their layout), and an id never sent is refused."""
    import pytest

    exact = (VECTORS / "cmu_02_01_walk_exact_60.rgst").read_bytes()
    full = added(exact)
    full.character_added.character_id = 1
    full.character_added.skeleton.skeleton_id = 3
    stub = stream_pb2.ServerMessage()
    stub.character_added.character_id = 2
    stub.character_added.skeleton.skeleton_id = 3
    stub.character_added.skeleton.codec_layout = layout_bytes(exact)
    d = FrameDecoder()
    d.apply(full)
    d.apply(stub)
    tick, key = read_stream(exact)[4][0]
    f = d.apply(
        stream_pb2.ServerMessage(
            frame=stream_pb2.Frame(
                tick=tick,
                characters=[
                    stream_pb2.CharacterFrame(character_id=1, payload=key),
                    stream_pb2.CharacterFrame(character_id=2, payload=key),
                ],
            )
        )
    )
    assert f is not None
    one, two = f.characters[1], f.characters[2]
    assert two.skeleton.names == one.skeleton.names and len(two.skeleton.names) > 0
    np.testing.assert_array_equal(two.local, one.local)
    unknown = stream_pb2.ServerMessage()
    unknown.character_added.character_id = 4
    unknown.character_added.skeleton.skeleton_id = 9
    unknown.character_added.skeleton.codec_layout = layout_bytes(exact)
    with pytest.raises(ValueError, match="skeleton 9, which this stream has not sent"):
        d.apply(unknown)
    d.reset()
    with pytest.raises(ValueError, match="not sent"):
        d.apply(stub)
