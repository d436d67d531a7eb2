"""Property: for random skeletons, clips and profiles, the Python decoder gives the Rust
decoder's bits. Each example writes a random BVH file (a random joint tree, channel orders,
offsets and frames), encodes it with the Rust encoder (`rigstream codec encode`), and
decodes the stream with `rigstream codec decode --json` and with `decode_stream`; every
local transform and tick must match to the bit. Bounded and derandomised (a fixed sequence
of examples), so a run takes seconds and a failure reproduces. Run by ./test.sh.
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rigstream import decode_stream

ROOT = Path(__file__).resolve().parents[3]
PROFILES = ["exact", "preview", "crowd", "raw"]
ROTATIONS = ["Xrotation", "Yrotation", "Zrotation"]
POSITIONS = ["Xposition", "Yposition", "Zposition"]


def _binary() -> str:
    env = os.environ.get("RIGSTREAM_BIN")
    if env:
        return env
    meta = subprocess.run(
        ["cargo", "metadata", "--format-version", "1", "--no-deps"],
        cwd=ROOT,
        capture_output=True,
        check=True,
        text=True,
    )
    return str(Path(json.loads(meta.stdout)["target_directory"]) / "debug" / "rigstream")


BIN = _binary()


def _num(x: float) -> str:
    return f"{x:.4f}"


@st.composite
def bvh_clips(draw: st.DrawFn) -> str:
    """A BVH file: 1..8 joints (each parent drawn among the earlier ones), the root with
    positions, some other joints with positions too, every rotation order, 1..12 frames."""
    n = draw(st.integers(1, 8))
    parents = [-1] + [draw(st.integers(0, i - 1)) for i in range(1, n)]
    offset = st.floats(-50, 50, allow_nan=False)
    channels = []
    for j in range(n):
        order = draw(st.permutations(ROTATIONS))
        moves = j == 0 or draw(st.booleans())
        channels.append((POSITIONS if moves else []) + list(order))
    offsets = [[draw(offset) for _ in range(3)] for _ in range(n)]
    frames = draw(st.integers(1, 12))
    frame_time = draw(st.sampled_from([1 / 24, 1 / 30, 1 / 60]))
    values = []
    for _ in range(frames):
        row = []
        for ch in channels:
            for c in ch:
                bound = 200.0 if c.endswith("position") else 180.0
                row.append(draw(st.floats(-bound, bound, allow_nan=False)))
        values.append(row)

    children: dict[int, list[int]] = {j: [] for j in range(n)}
    for j, p in enumerate(parents[1:], start=1):
        children[p].append(j)
    lines = ["HIERARCHY"]

    def joint(j: int, depth: int) -> None:
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if j == 0 else 'JOINT'} J{j}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {' '.join(_num(v) for v in offsets[j])}")
        lines.append(f"{pad}  CHANNELS {len(channels[j])} {' '.join(channels[j])}")
        for c in children[j]:
            joint(c, depth + 1)
        if not children[j]:
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET 0 1 0", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    joint(0, 0)
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {frame_time:.6f}"]
    lines += [" ".join(_num(v) for v in row) for row in values]
    return "\n".join(lines) + "\n"


def _run(*args: str) -> str:
    r = subprocess.run([BIN, *args], capture_output=True, text=True, check=False)
    assert r.returncode == 0, f"rigstream {' '.join(args)} failed: {r.stderr}"
    return r.stdout


@settings(
    max_examples=60,
    derandomize=True,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    clip=bvh_clips(),
    profile=st.sampled_from(PROFILES),
    hz=st.sampled_from([10.0, 24.0, 30.0, 60.0]),
    unit_scale=st.sampled_from([0.01, 0.1, 1.0]),
)
def test_python_decoder_matches_the_rust_decoder_bit_for_bit(
    clip: str, profile: str, hz: float, unit_scale: float
) -> None:
    with tempfile.TemporaryDirectory(prefix="rigstream-prop-") as d:
        src, out = Path(d) / "clip.bvh", Path(d) / "clip.rgst"
        src.write_text(clip)
        _run("codec", "encode", str(src), "--hz", str(hz), "--profile", profile,
             "--unit-scale", str(unit_scale), "--out", str(out))  # fmt: skip
        rust = json.loads(_run("codec", "decode", str(out), "--json"))
        stream = decode_stream(out.read_bytes())
    frames = rust["frames"]
    assert stream.profile == rust["profile"] == profile
    assert stream.joint_names == rust["joints"]
    assert stream.parents == rust["parents"]
    assert [int(t) for t in stream.ticks] == [f["tick"] for f in frames]
    want = np.array([f["local"] for f in frames], dtype=np.float32).reshape(stream.local.shape)
    got = stream.local.astype(np.float32)
    mismatch = np.argwhere(got.view(np.uint32) != want.view(np.uint32))
    assert mismatch.size == 0, f"first differing (frame, joint, value): {mismatch[:3].tolist()}"


def test_the_rust_binary_is_there() -> None:
    """The property test needs the CLI; say so plainly when it is missing."""
    if not Path(BIN).exists():
        pytest.fail(f"{BIN} is missing: cargo build -p rigstream-cli (or set RIGSTREAM_BIN)")
