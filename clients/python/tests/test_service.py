"""The Python client against a real `rigstream serve` process (started here on 127.0.0.1:0
with its own data directory and the bundled assets)."""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

import rigstream
from rigstream.gltf import skinned_primitives
from rigstream.poses import model_matrices, transform_row
from rigstream.v1 import control_pb2

ROOT = Path(__file__).resolve().parents[3]

SCENARIO = """
tick_rate = 60
[[asset]]
name = "fox"
file = "Fox.glb"
[[asset]]
name = "man"
file = "CesiumMan.glb"
[[character]]
name = "fox"
asset = "fox"
clip = "Walk"
[[character]]
name = "man"
asset = "man"
clip = "0"
position = [2.0, 0.0, 0.0]
"""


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
    target = Path(json.loads(meta.stdout)["target_directory"])
    return str(target / "debug" / "rigstream")


@pytest.fixture(scope="module")
def server():
    data = Path(tempfile.mkdtemp(prefix="rigstream-py-"))
    proc = subprocess.Popen(
        [
            _binary(),
            "serve",
            "--http",
            "127.0.0.1:0",
            "--grpc",
            "127.0.0.1:0",
            "--data-dir",
            str(data),
            "--assets-dir",
            str(ROOT / "assets"),
            "--no-demo",
        ],
        stdout=subprocess.PIPE,
        stderr=sys.stderr,
        text=True,
        env={**os.environ, "RIGSTREAM_LOG": "warn"},
    )
    line = json.loads(proc.stdout.readline())
    assert line["event"] == "listening"
    token = (data / "admin-token").read_text().strip()
    yield {"grpc": line["grpc"], "http": line["http"], "token": token}
    proc.terminate()
    assert proc.wait(timeout=20) == 0
    shutil.rmtree(data, ignore_errors=True)


@pytest.fixture
def client(server):
    with rigstream.Client(server["grpc"], server["token"], http=server["http"]) as c:
        yield c


def _paused_scene(client: rigstream.Client) -> str:
    scene = client.create_scene("py", SCENARIO).id
    client.pause(scene)
    return scene


def _compare_with_state(frame: rigstream.Frame, state: control_pb2.SceneState) -> None:
    assert frame.tick == state.tick
    assert len(frame.characters) == len(state.characters)
    for c in state.characters:
        pose = frame.characters[c.character_id]
        want = np.array([transform_row(t) for t in c.local], dtype=np.float32)
        assert pose.local.shape == want.shape
        # The exact profile keeps every virtual vertex within 0.1 mm: rotations within a few
        # 1e-3, translations within 1e-3 of their size.
        q, w = pose.local[:, 3:7], want[:, 3:7]
        sign = np.sign(np.sum(q * w, axis=1, keepdims=True))
        assert np.abs(q * sign - w).max() < 5e-3
        scale = np.maximum(1.0, np.abs(want[:, 0:3]).max(axis=1, keepdims=True))
        assert (np.abs(pose.local[:, 0:3] - want[:, 0:3]) / scale).max() < 1e-3
        assert np.abs(pose.world[0:3] - transform_row(c.world)[0:3]).max() < 1e-3
        # Model matrices are the same FK of the server's own local poses.
        mine = pose.model.astype(np.float64)
        theirs = model_matrices(pose.skeleton.parents, want, transform_row(c.world))
        assert np.abs(mine - theirs).max() < 1e-2


@pytest.mark.parametrize("transport", ["grpc", "ws"])
def test_subscribe_decodes_the_servers_own_poses(client, transport):
    scene = _paused_scene(client)
    sub = client.subscribe(scene, transport=transport, profile="exact", events=True)
    it = iter(sub)
    stepped = client.step(scene, 8).tick
    frames = []
    while not frames or frames[-1].tick != stepped:
        frames.append(next(it))
    # The paused tick's keyframes on joining, then one frame per stepped tick.
    assert [f.tick for f in frames] == list(range(stepped - 8, stepped + 1))
    _compare_with_state(frames[-1], client.state(scene))
    assert frames[-1].latency_s > 0
    sub.close()
    client.delete_scene(scene)


def test_reconnect_resyncs_from_keyframes(client):
    scene = client.create_scene("py-reconnect", SCENARIO).id
    sub = client.subscribe(scene, transport="ws", profile="preview")
    it = iter(sub)
    first = [next(it) for _ in range(5)]
    sub.drop_connection()
    after = [next(it) for _ in range(5)]
    assert sub.reconnects == 1
    assert after[0].tick > first[-1].tick
    assert set(after[-1].characters) == {0, 1}
    sub.close()
    client.delete_scene(scene)


def test_control_calls_and_errors_carry_the_servers_message(client):
    scene = _paused_scene(client)
    assert scene in [s.id for s in client.list_scenes()]
    fox_hash = client.state(scene).characters[0].asset_hash
    info = client.get_asset(fox_hash)
    assert "Survey" in info.clips and info.name == "Fox.glb"
    new_id = client.spawn(scene, fox_hash, clip="Run", position=(3.0, 0.0, 0.0))
    cmd = control_pb2.Command(character_id=new_id, speed=1.5)
    ack = client.send_commands(scene, [cmd])
    assert ack.journal_seq > 0
    client.step(scene, 2)
    assert len(client.state(scene).characters) == 3
    assert client.download_asset(fox_hash)[:4] == b"glTF"

    with pytest.raises(rigstream.NotFoundError, match="no scene `sc_missing`"):
        client.get_scene("sc_missing")
    bad = control_pb2.Command(character_id=0)
    bad.play.clip = "Moonwalk"
    with pytest.raises(rigstream.InvalidArgumentError, match="no clip `Moonwalk`"):
        client.send_commands(scene, [bad])
    client.pause(scene, False)
    with pytest.raises(rigstream.FailedPreconditionError, match="paused"):
        client.step(scene, 1)
    with pytest.raises(rigstream.InvalidArgumentError, match=r"scene\.toml:1:"):
        client.create_scene("broken", "tick_rate = 'fast'")
    with (
        rigstream.Client(client.target, "rst_nope.nope") as anon,
        pytest.raises(rigstream.UnauthenticatedError, match="not valid"),
    ):
        anon.list_scenes()
    tenant = client.create_tenant("viewer-co")
    viewer = client.create_token(tenant.id, "view")
    with rigstream.Client(client.target, viewer.secret) as v:
        assert v.list_scenes() == []
        with pytest.raises(rigstream.PermissionDeniedError, match="control"):
            v.create_scene("nope")
    client.delete_scene(scene)


def test_async_client_streams_over_both_transports(server):
    async def run(transport: str) -> list[int]:
        c = rigstream.AsyncClient(server["grpc"], server["token"], http=server["http"])
        scene = (await c.create_scene("async", SCENARIO)).id
        await c.pause(scene)
        ticks: list[int] = []

        async def consume() -> None:
            async for f in c.subscribe(scene, transport=transport):
                ticks.append(f.tick)
                if len(ticks) == 4:
                    return

        task = asyncio.create_task(consume())
        await asyncio.sleep(0.3)
        await c.step(scene, 4)
        await asyncio.wait_for(task, 20)
        await c.close()
        return ticks

    for transport in ("grpc", "ws"):
        ticks = asyncio.run(run(transport))
        assert ticks == list(range(ticks[0], ticks[0] + 4))


def test_cpu_and_wgpu_skinning_agree(client):
    scene = _paused_scene(client)
    sub = client.subscribe(scene, profile="exact")
    it = iter(sub)
    client.step(scene, 20)
    frame = next(it)
    while frame.tick != client.state(scene).tick:
        frame = next(it)
    man = frame.characters[1]
    glb = client.download_asset(man.skeleton.asset_hash)
    prim = skinned_primitives(glb)[0]
    palette = man.palette(prim.skin)
    cpu = rigstream.skin_cpu(prim.positions, prim.joints, prim.weights, palette)
    # The skinned mesh moved away from its bind pose.
    assert np.abs(cpu - prim.positions).max() > 1e-3
    from rigstream.gpu import GpuSkinner

    gpu = GpuSkinner(prim.positions, prim.joints, prim.weights)
    out = gpu.skin(palette)
    assert out.shape == cpu.shape
    assert np.abs(out - cpu).max() < 1e-5, np.abs(out - cpu).max()
    sub.close()
    client.delete_scene(scene)


def test_committed_stubs_match_the_proto_files(tmp_path):
    subprocess.run(
        ["bash", str(ROOT / "clients/python/generate.sh"), str(tmp_path)],
        check=True,
        env={**os.environ, "PYTHON": sys.executable},
    )
    pkg = ROOT / "clients/python/src/rigstream/v1"
    for f in sorted((tmp_path / "rigstream/v1").glob("*.py*")):
        if f.name == "__init__.py":
            continue
        assert f.read_bytes() == (pkg / f.name).read_bytes(), f"{f.name}: run generate.sh"
