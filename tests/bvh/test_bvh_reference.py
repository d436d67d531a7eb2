"""Compares `rigstream asset pose` joint world positions on every BVH in tests/assets/bvh
with an independent reference: the file parsed by the `bvh` package (PyPI, MIT) and
forward kinematics done here in float64 with numpy, at 6 frames per file. Tolerance: 1e-6
of the skeleton's height, in file units (unit scale 1). The height is the largest extent of
the rest skeleton (OFFSETs only, End Sites included), so it does not shrink when the
performer lies down and does not depend on which axis a rig calls up.

Conventions checked: rotation channels compose intrinsically in the listed order, position
channels replace OFFSET. End Sites are skipped (the `bvh` package does not list them as
joints); a second test checks them.

    RIGSTREAM_BIN=target/debug/rigstream python -m pytest tests/bvh
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from bvh import Bvh

ROOT = Path(__file__).resolve().parents[2]
BIN = os.environ.get("RIGSTREAM_BIN", str(ROOT / "target" / "debug" / "rigstream"))
FILES = sorted((ROOT / "tests" / "assets" / "bvh").glob("*.bvh"))
TOLERANCE = 1e-6


def rigstream_pose(path: Path, time: float) -> dict:
    out = subprocess.run(
        [BIN, "asset", "pose", str(path), "--time", repr(time), "--json"],
        check=True,
        capture_output=True,
    )
    return json.loads(out.stdout)


def axis_rotation(axis: str, degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    if axis == "X":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "Y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def reference_world_positions(mocap: Bvh, frame: int) -> dict[str, np.ndarray]:
    world: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name in mocap.get_joints_names():
        channels = mocap.joint_channels(name)
        values = mocap.frame_joint_channels(frame, name, channels)
        translation = np.array(mocap.joint_offset(name), dtype=np.float64)
        rotation = np.eye(3)
        for ch, v in zip(channels, values):
            if ch.endswith("position"):
                translation["XYZ".index(ch[0])] = v
            else:
                rotation = rotation @ axis_rotation(ch[0], v)
        parent = mocap.joint_parent(name)
        if parent is None:
            world[name] = (rotation, translation)
        else:
            pr, pt = world[parent.name]
            world[name] = (pr @ rotation, pt + pr @ translation)
    return {n: t for n, (_, t) in world.items()}


def rest_height(path: Path) -> float:
    """Largest axis extent of the skeleton built from OFFSETs alone (End Sites included)."""
    points = [np.zeros(3)]
    stack: list[np.ndarray] = []
    current = np.zeros(3)
    for line in path.read_text().splitlines():
        words = line.split()
        if not words:
            continue
        if words[0] == "MOTION":
            break
        if words[0] == "{":
            stack.append(current)
        elif words[0] == "}":
            current = stack.pop()
        elif words[0] == "OFFSET":
            base = stack[-2] if len(stack) > 1 else np.zeros(3)
            current = base + np.array([float(w) for w in words[1:4]])
            stack[-1] = current
            points.append(current)
    pts = np.array(points)
    return float((pts.max(axis=0) - pts.min(axis=0)).max())


@pytest.mark.parametrize("path", FILES, ids=[p.name for p in FILES])
def test_joint_world_positions_match_reference(path: Path) -> None:
    mocap = Bvh(path.read_text())
    height = rest_height(path)
    assert height > 0
    frames = mocap.nframes
    worst = 0.0
    checked = 0
    for frame in sorted(
        {0, 1, frames // 3, frames // 2, (4 * frames) // 5, frames - 1}
    ):
        ref = reference_world_positions(mocap, frame)
        ours = rigstream_pose(path, frame * mocap.frame_time)
        positions = {
            j["name"]: np.array(j["world"][12:15])
            for j in ours["joints"]
            if not j["end_site"]
        }
        assert set(positions) == set(ref), "same joint names"
        for name, p in positions.items():
            d = float(np.linalg.norm(p - ref[name])) / height
            worst = max(worst, d)
            assert d <= TOLERANCE, (
                f"{path.name} frame {frame}: {name} off by {d:.3g} of the height"
            )
        checked += 1
    print(f"{path.name}: {checked} frames, worst {worst:.3g} of skeleton height")
    assert checked >= 5


def test_end_sites_are_leaves_below_their_joint() -> None:
    ours = rigstream_pose(FILES[0], 0.0)
    by_node = {j["node"]: j for j in ours["joints"]}
    ends = [j for j in ours["joints"] if j["end_site"]]
    assert ends, "End Sites are part of the skeleton"
    for e in ends:
        assert e["name"] == by_node[e["parent"]]["name"] + "_EndSite"
