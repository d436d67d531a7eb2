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
MANIFEST = json.loads((VECTORS / "vectors.json").read_text())
MALFORMED = json.loads((VECTORS / "malformed" / "malformed.json").read_text())


def expected(entry: dict) -> np.ndarray:
    raw = np.frombuffer((VECTORS / entry["expected"]).read_bytes(), dtype="<u4")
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


@pytest.mark.parametrize("entry", MANIFEST["vectors"], ids=lambda e: e["name"])
def test_vector_decodes_to_the_bit(entry: dict) -> None:
    stream = decode_stream((VECTORS / entry["stream"]).read_bytes())
    assert stream.profile == entry["profile"]
    assert len(stream.joint_names) == entry["joints"]
    got, want = decoded_bits(stream), expected(entry)
    mismatch = np.argwhere(got != want)
    assert mismatch.size == 0, f"first differing (frame, value): {mismatch[:3].tolist()}"


@pytest.mark.parametrize("case", MALFORMED["cases"], ids=lambda c: c["file"])
def test_malformed_stream_gives_the_listed_error(case: dict) -> None:
    data = (VECTORS / "malformed" / case["file"]).read_bytes()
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
