"""The shared test vectors (tests/vectors/) decode to the bit, and the malformed corpus gives
the listed error codes. Run by the repository's ./test.sh."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

import numpy as np
import pytest

from rigstream import CodecError, decode_stream

VECTORS = Path(__file__).resolve().parents[3] / "tests" / "vectors"
# The current vectors, and those of format versions 1 and 2 (tests/vectors/v1/, v2/), which
# must keep decoding: (directory, manifest entry) pairs.
DIRS = [VECTORS, VECTORS / "v1", VECTORS / "v2"]
ENTRIES = [(d, e) for d in DIRS for e in json.loads((d / "vectors.json").read_text())["vectors"]]
CASES = [
    (d, c)
    for d in DIRS
    for c in json.loads((d / "malformed" / "malformed.json").read_text())["cases"]
]


def _id(item: tuple[Path, dict]) -> str:
    d, e = item
    tag = "" if d == VECTORS else d.name + "/"
    return tag + e.get("name", e.get("file", ""))


def expected(d: Path, entry: dict) -> np.ndarray:
    raw = np.frombuffer((d / entry["expected"]).read_bytes(), dtype="<u4")
    per_frame = 10 + 10 * entry["joints"] + entry["morph_weights"] + 1
    assert raw.size == per_frame * entry["frames"]
    return raw.reshape(entry["frames"], per_frame)


def decoded_bits(stream) -> np.ndarray:
    frames = len(stream.ticks)
    parts = [
        stream.world.reshape(frames, -1),
        stream.local.reshape(frames, -1),
        stream.morph.reshape(frames, -1),
        stream.physics.reshape(frames, 1),
    ]
    return np.concatenate(parts, axis=1).astype(np.float32).view(np.uint32)


@pytest.mark.parametrize("item", ENTRIES, ids=_id)
def test_vector_decodes_to_the_bit(item: tuple[Path, dict]) -> None:
    d, entry = item
    stream = decode_stream((d / entry["stream"]).read_bytes())
    assert stream.profile == entry["profile"]
    assert len(stream.joint_names) == entry["joints"]
    got, want = decoded_bits(stream), expected(d, entry)
    mismatch = np.argwhere(got != want)
    assert mismatch.size == 0, f"first differing (frame, value): {mismatch[:3].tolist()}"


@pytest.mark.parametrize("item", CASES, ids=_id)
def test_malformed_stream_gives_the_listed_error(item: tuple[Path, dict]) -> None:
    d, case = item
    data = (d / "malformed" / case["file"]).read_bytes()
    with pytest.raises(CodecError) as err:
        decode_stream(data)
    assert err.value.code == case["error"], str(err.value)


def test_every_truncation_is_a_codec_error() -> None:
    data = (VECTORS / "synthetic_exact_30.rgst").read_bytes()
    for cut in range(len(data)):
        with pytest.raises(CodecError):
            decode_stream(data[:cut])


def test_byte_flips_never_raise_anything_but_codec_errors() -> None:
    data = bytearray((VECTORS / "synthetic_exact_30.rgst").read_bytes())
    rng = np.random.default_rng(7)
    for i in rng.integers(0, len(data), 300):
        flipped = bytearray(data)
        flipped[i] ^= 1 << int(rng.integers(0, 8))
        with contextlib.suppress(CodecError):
            decode_stream(bytes(flipped))


def test_crowd_vectors_carry_rice_deltas_of_both_kinds() -> None:
    """The crowd vectors exercise kinds 5 (gap varint) and 6 (next tick) and decode."""
    from rigstream.codec import read_stream

    kinds = set()
    for name in ("cmu_02_01_walk_crowd_60", "synthetic_crowd_30"):
        data = (VECTORS / f"{name}.rgst").read_bytes()
        _, _, _, layout, frames = read_stream(data)
        assert layout.profile == "crowd"
        kinds |= {f[0] for _, f in frames[1:]}
        assert decode_stream(data).profile == "crowd"
    assert kinds == {0x35, 0x36}
