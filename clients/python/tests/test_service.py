"""The Python client against a real `rigstream serve` process (started here on 127.0.0.1:0
with its own data directory and the bundled assets)."""

from __future__ import annotations

import asyncio
import contextlib
import inspect
import itertools
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import grpc
import numpy as np
import pytest

import rigstream
from rigstream.gltf import skinned_primitives
from rigstream.gpu import INSTALL_HINT, require_wgpu
from rigstream.poses import model_matrices, transform_row
from rigstream.v1 import control_pb2

ROOT = Path(__file__).resolve().parents[3]
EXAMPLES = ROOT / "clients/python/examples"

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
    proc, addresses = _serve(data)
    yield addresses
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


def _compare_with_state(frame: rigstream.Frame, state: rigstream.SceneState) -> None:
    assert frame.tick == state.tick
    assert len(frame.characters) == len(state.characters)
    for c in state.characters:
        pose = frame.characters[c.character_id]
        want = c.local
        assert pose.local.shape == want.shape
        # The exact profile keeps every virtual vertex within 0.1 mm: rotations within a few
        # 1e-3, translations within 1e-3 of their size.
        q, w = pose.local[:, 3:7], want[:, 3:7]
        sign = np.sign(np.sum(q * w, axis=1, keepdims=True))
        assert np.abs(q * sign - w).max() < 5e-3
        scale = np.maximum(1.0, np.abs(want[:, 0:3]).max(axis=1, keepdims=True))
        assert (np.abs(pose.local[:, 0:3] - want[:, 0:3]) / scale).max() < 1e-3
        assert np.abs(pose.world[0:3] - c.world[0:3]).max() < 1e-3
        # Model matrices are the same FK of the server's own local poses.
        mine = pose.model.astype(np.float64)
        theirs = model_matrices(pose.skeleton.parents, want, c.world)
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


def test_control_calls_return_typed_results(client):
    created = client.create_scene("py-typed", SCENARIO)
    assert isinstance(created, rigstream.Scene)
    assert isinstance(created.proto, control_pb2.Scene)
    assert created.name == "py-typed" and created.tick_rate_hz == 60
    assert created.character_count == 2
    paused = client.pause(created.id)
    assert isinstance(paused, rigstream.Ack) and paused.journal_seq > 0
    scene = client.get_scene(created.id)
    assert scene.id == created.id and scene.paused and scene.tick == paused.tick
    assert client.find_scene("py-typed").id == created.id
    stepped = client.step(scene.id, 3)
    assert stepped.tick == scene.tick + 3 and stepped.journal_seq > paused.journal_seq

    state = client.state(scene.id)
    assert isinstance(state, rigstream.SceneState)
    assert state.tick == stepped.tick and len(state.digest) > 0
    assert [c.character_id for c in state.characters] == [0, 1]
    man = state.character(1)
    assert man.local.dtype == np.float32 and man.local.shape[1] == 10
    assert man.world.shape == (10,) and man.world[0] == pytest.approx(2.0)
    # The arrays are poses.py's rows of the protobuf message kept as `.proto`.
    want = np.array([transform_row(t) for t in man.proto.local], dtype=np.float32)
    assert np.array_equal(man.local, want)
    with pytest.raises(KeyError, match="no character 7"):
        state.character(7)

    info = client.get_asset(man.asset_hash)
    assert isinstance(info, rigstream.AssetInfo) and info.name == "CesiumMan.glb"
    assert info.skeleton is not None and len(info.skeleton.names) == man.local.shape[0]
    assert info.hash in [a.hash for a in client.list_assets()]
    tenant = client.create_tenant("typed-co")
    assert isinstance(tenant, rigstream.Tenant) and tenant.name == "typed-co"
    token = client.create_token(tenant.id, "control")
    assert "control" in token.scopes and token.tenant_id == tenant.id
    assert token.secret and token.secret not in repr(token)
    ticket = client.create_ticket(scene.id)
    assert ticket.ticket and ticket.expires_unix_ns > 0
    client.delete_scene(scene.id)


def test_find_scene_lists_the_scenes_when_the_name_is_missing(client):
    scene = client.create_scene("py-listed").id
    with pytest.raises(rigstream.NotFoundError, match="no scene named 'nope'") as e:
        client.find_scene("nope")
    assert f"'py-listed' ({scene})" in e.value.message
    client.delete_scene(scene)


def test_commands_as_dicts_in_the_json_apis_shape_and_in_snake_case(client):
    camel = {"characterId": 0, "play": {"clip": "Run", "fadeInS": 0.25, "easing": "EASING_SINE_IN"}}
    snake = {"character_id": 0, "play": {"clip": "Run", "fade_in_s": 0.25, "easing": 15}}
    assert rigstream.command(camel) == rigstream.command(snake)
    assert rigstream.command(camel).play.easing == control_pb2.EASING_SINE_IN
    # 64-bit ids may be JSON strings, as the JSON API writes them.
    assert rigstream.command({"characterId": "1", "speed": 2}).character_id == 1

    scene = _paused_scene(client)
    first = client.send_commands(scene, camel)
    second = client.send_commands(
        scene,
        [
            snake,
            {"characterId": 1, "layerWeight": {"weight": 0.5, "rampS": 0.1}},
            control_pb2.Command(character_id=1, speed=1.5),
        ],
    )
    assert second.journal_seq > first.journal_seq
    # The dict reached the server field by field: it checks the clip's name.
    with pytest.raises(rigstream.InvalidArgumentError, match="no clip `Moonwalk`"):
        client.send_commands(scene, {"characterId": 0, "crossfade": {"clip": "Moonwalk"}})
    client.delete_scene(scene)


def test_a_bad_command_key_names_the_key_and_the_valid_ones(client):
    with pytest.raises(ValueError, match="unknown key 'charId' for a Command") as e:
        rigstream.command({"charId": 0, "speed": 1.0})
    assert "characterId (character_id)" in str(e.value)
    assert "layerWeight (layer_weight)" in str(e.value)
    with pytest.raises(ValueError, match=r"commands\[1\]\.play: unknown key 'clipName'") as e:
        client.send_commands("sc_unused", [{"speed": 1.0}, {"play": {"clipName": "Walk"}}])
    assert "fadeInS (fade_in_s)" in str(e.value)
    with pytest.raises(ValueError, match="Invalid enum value EASING_WOBBLE"):
        rigstream.command({"play": {"clip": "Walk", "easing": "EASING_WOBBLE"}})
    with pytest.raises(ValueError, match="multiple"):
        rigstream.command({"speed": 1.0, "seekS": 0.5})
    with pytest.raises(TypeError, match=r"a dict or a rigstream\.v1\.Command"):
        rigstream.command("play Walk")


def test_collect_stacks_frames_with_nan_for_absent_characters(client):
    scene = _paused_scene(client)
    fox_hash = client.state(scene).characters[0].asset_hash
    with client.subscribe(scene, profile="exact") as sub:
        start = client.step(scene, 2).tick - 2
        new_id = client.spawn(scene, fox_hash, clip="Walk", position=(-2.0, 0.0, 0.0))
        client.step(scene, 2)
        client.despawn(scene, 0)
        end = client.step(scene, 2).tick
        arrays = rigstream.collect(sub, end - start + 1)
        state = client.state(scene)
        assert arrays.ticks.shape == (7,) and arrays.ticks.dtype == np.int64
        assert list(arrays.ticks) == list(range(start, end + 1))
        assert np.all(np.diff(arrays.sim_time_s) > 0)
        assert arrays.character_ids == [0, 1, new_id]
        for cid in arrays.character_ids:
            joints = len(arrays.skeletons[cid].names)
            assert arrays.local[cid].shape == (7, joints, 10)
            assert arrays.world[cid].shape == (7, 10)
            present = arrays.present[cid]
            assert np.isnan(arrays.local[cid][~present]).all()
            assert not np.isnan(arrays.local[cid][present]).any()
            assert not np.isnan(arrays.world[cid][present]).any()
        assert arrays.present[1].all()
        # The spawned fox is absent before its tick, the despawned one after its tick.
        spawned, removed = arrays.present[new_id], arrays.present[0]
        assert not spawned[0] and spawned[-1] and np.all(np.diff(spawned.astype(int)) >= 0)
        assert removed[0] and not removed[-1] and np.all(np.diff(removed.astype(int)) <= 0)
        # The last frame is the server's state (rotations up to the quaternion's sign).
        q, w = arrays.local[1][-1, :, 3:7], state.character(1).local[:, 3:7]
        assert np.abs(q * np.sign(np.sum(q * w, axis=1, keepdims=True)) - w).max() < 5e-3
        # The same subscription goes on where the last collect stopped.
        client.step(scene, 1)
        assert list(rigstream.collect(sub, 1).ticks) == [end + 1]
    client.delete_scene(scene)


def test_async_client_has_the_sync_clients_calls():
    def calls(cls: type) -> dict[str, inspect.Signature]:
        return {
            name: inspect.signature(f)
            for name, f in vars(cls).items()
            if callable(f) and not name.startswith("_")
        }

    # Streams differ by flavour (an iterator or an async one, a push stream on a thread or
    # a task); a push stream's arguments do not.
    sync, async_ = calls(rigstream.Client), calls(rigstream.AsyncClient)
    assert set(sync) == set(async_)
    del sync["subscribe"], async_["subscribe"]
    assert list(sync.pop("push_poses").parameters) == list(async_.pop("push_poses").parameters)
    for name, sig in sync.items():
        assert list(sig.parameters) == list(async_[name].parameters), name
        assert sig.return_annotation == async_[name].return_annotation, name


def test_async_client_streams_and_collects_over_both_transports(server):
    async def run(transport: str) -> rigstream.FrameArrays:
        async with rigstream.AsyncClient(server["grpc"], server["token"], http=server["http"]) as c:
            scene = await c.create_scene("async", SCENARIO)
            assert isinstance(scene, rigstream.Scene)
            assert (await c.find_scene("async")).name == "async"
            await c.pause(scene.id)
            ack = await c.send_commands(scene.id, {"characterId": 0, "speed": 2.0})
            assert isinstance(ack, rigstream.Ack) and ack.journal_seq > 0
            frames = c.subscribe(scene.id, transport=transport)
            async with contextlib.aclosing(frames):
                task = asyncio.create_task(rigstream.collect_async(frames, 4))
                await asyncio.sleep(0.3)
                await c.step(scene.id, 4)
                arrays = await asyncio.wait_for(task, 20)
            state = await c.state(scene.id)
            assert isinstance(state, rigstream.SceneState)
            assert state.tick >= arrays.ticks[-1]
            await c.delete_scene(scene.id)
            return arrays

    for transport in ("grpc", "ws"):
        arrays = asyncio.run(run(transport))
        assert list(arrays.ticks) == list(range(arrays.ticks[0], arrays.ticks[0] + 4))
        assert arrays.local[0].shape[:1] == (4,) and arrays.present[0].all()


def _example(name: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_examples_take_a_scene_by_name_and_list_the_scenes_when_it_is_missing(server, tmp_path):
    with rigstream.Client(server["grpc"], server["token"]) as c:
        scene = c.create_scene("py-example", SCENARIO).id
    out = _example("stream_poses.py", server["grpc"], server["token"], "--scene", "nope")
    assert out.returncode == 1
    assert "no scene named 'nope'" in out.stderr and f"'py-example' ({scene})" in out.stderr
    out = _example(
        "stream_poses.py", server["grpc"], server["token"], "--scene", "py-example", "--frames", "2"
    )
    assert out.returncode == 0, out.stderr
    assert f"scene {scene} (py-example)" in out.stdout and out.stdout.count("latency") == 2
    npz = tmp_path / "poses.npz"
    args = ("--scene", "py-example", "--frames", "3", "--out", str(npz))
    out = _example("collect_npz.py", server["grpc"], server["token"], *args)
    assert out.returncode == 0, out.stderr
    with np.load(npz) as saved:
        assert saved["ticks"].shape == (3,) and saved["local_1"].shape[0] == 3
        assert saved["present_0"].all()


def test_a_missing_wgpu_says_how_to_install_the_gpu_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "wgpu", None)
    with pytest.raises(ImportError, match=re.escape(INSTALL_HINT)):
        require_wgpu()
    assert "pip install 'rigstream[gpu]'" in INSTALL_HINT
    assert "pip install './clients/python[gpu]'" in INSTALL_HINT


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


def test_a_third_rate_stream_interpolated_to_60_hz_tracks_the_full_rate_stream(client):
    """The walking CesiumMan streamed every third tick, filled in by ``at_display_rate``,
    against the full-rate stream of the same ticks: the blended ticks land on the full
    stream's ticks, and blending is closer to them than holding the last frame."""
    scene = _paused_scene(client)
    with (
        client.subscribe(scene, profile="exact") as full,
        client.subscribe(scene, profile="exact", rate_divisor=3) as third,
    ):
        client.step(scene, 30)
        every = {}
        for f in full:
            every[f.tick] = f
            if len(every) == 31:
                break
        last = max(every)
        received = []
        for f in third:
            received.append(f)
            if f.tick > last - 3:
                break
    client.delete_scene(scene)
    assert len(received) >= 8
    assert all(b.tick - a.tick == 3 for a, b in itertools.pairwise(received[1:]))

    def positions(pose: rigstream.CharacterPose) -> np.ndarray:
        return pose.model.astype(np.float64)[:, :3, 3]

    blended, held = [], []
    shown = [d for d in rigstream.at_display_rate(received) if d.tick >= received[1].tick]
    assert [d.tick for d in shown] == list(range(received[1].tick, received[-1].tick + 1))
    for d in shown:
        if not d.interpolated:
            continue
        truth = positions(every[int(d.tick)].characters[1])
        blended.append(np.linalg.norm(positions(d.characters[1]) - truth, axis=1).max())
        hold = max((f for f in received if f.tick <= d.tick), key=lambda f: f.tick)
        held.append(np.linalg.norm(positions(hold.characters[1]) - truth, axis=1).max())
    assert len(blended) >= 10
    mm = 1000 * np.array([max(blended), np.mean(blended), np.mean(held)])
    print(f"rate 3 → 60 Hz: blended max {mm[0]:.2f}, mean {mm[1]:.2f}; held mean {mm[2]:.2f} mm")
    # CesiumMan walks about 1 m/s: holding a frame for up to 2 ticks misses by centimetres;
    # blending keeps within a few millimetres of the full-rate poses.
    assert max(blended) < 0.02, max(blended)
    assert np.mean(blended) < 0.5 * np.mean(held), (np.mean(blended), np.mean(held))


# Viewer budgets (docs/viewer-budgets.md): a Fox at its real size (0.75 m) at the origin and
# CesiumMan 2 m to its side, a camera 6 m in front of them.
VIEW_SCENARIO = SCENARIO.replace('file = "Fox.glb"', 'file = "Fox.glb"\nscale = 0.01')
FACING = rigstream.Camera.look_at((1.0, 1.0, 6.0), (1.0, 0.8, 0.0), height=720, width=1280)
# The same eye looking the other way: both characters 6 m behind it.
AWAY = rigstream.Camera.look_at((1.0, 1.0, 6.0), (1.0, 1.0, 12.0), height=720, width=1280)
BUDGET = 1_000_000


def _frames(it, n: int) -> list[rigstream.Frame]:
    return [next(it) for _ in range(n)]


@pytest.mark.parametrize("transport", ["grpc", "ws"])
def test_a_view_is_accepted_and_frames_flow(client, transport):
    scene = client.create_scene("py-view", VIEW_SCENARIO).id
    view = rigstream.View(FACING, BUDGET)
    with client.subscribe(scene, transport=transport, view=view) as sub:
        it = iter(sub)
        first = _frames(it, 30)
        assert set(first[-1].characters) == {0, 1}
        assert all(b.tick > a.tick for a, b in itertools.pairwise(first))
        # A new budget keeps the camera; both characters stay in view.
        assert sub.set_view(budget_bytes_per_s=BUDGET // 2) == rigstream.View(FACING, BUDGET // 2)
        later = _frames(it, 30)
        assert set(later[-1].characters) == {0, 1}
        assert list(sub.view_rejections) == []
    client.delete_scene(scene)


@pytest.mark.parametrize("transport", ["grpc", "ws"])
def test_a_nan_camera_is_refused_naming_the_field_and_frames_keep_coming(client, transport):
    scene = client.create_scene("py-view-nan", VIEW_SCENARIO).id
    seen: list[rigstream.ViewRejection] = []
    with client.subscribe(
        scene,
        transport=transport,
        view=rigstream.View(FACING, BUDGET),
        on_view_rejected=seen.append,
    ) as sub:
        it = iter(sub)
        _frames(it, 5)
        bad = sub.set_view(camera=rigstream.Camera(position=(math.nan, 1.0, 6.0)))
        frames = []
        while not sub.view_rejections:
            frames.append(next(it))
            assert len(frames) < 300, "no ViewRejected within 5 s"
        r = sub.view_rejections[0]
        assert r.field == "camera.position.x" and "NaN" in r.reason, r
        assert r.retry_after_ms == 0 and seen == [r]
        # The client's mirror of the checks names the same field.
        assert bad.check() is not None and bad.check()[0] == r.field
        # The stream goes on with the last valid view: both characters, ticks advancing.
        after = _frames(it, 20)
        assert all(b.tick > a.tick for a, b in itertools.pairwise(after))
        assert set(after[-1].characters) == {0, 1}
        # A bad budget names its field too.
        sub.set_view(rigstream.View(FACING, 100))
        while len(sub.view_rejections) < 2:
            next(it)
        assert sub.view_rejections[1].field == "budget_bytes_per_s"
    client.delete_scene(scene)


@pytest.mark.parametrize("transport", ["grpc", "ws"])
def test_set_view_faster_than_ten_a_second_is_coalesced_by_the_client(client, transport):
    """A view set on every received frame (60 a second) for 1.5 s: the client sends at most
    10 a second, the newest of each slot, and the server refuses none."""
    scene = client.create_scene("py-view-fast", VIEW_SCENARIO).id
    with client.subscribe(scene, transport=transport, view=rigstream.View(FACING, BUDGET)) as sub:
        it = iter(sub)
        start = time.monotonic()
        sets = 0
        while time.monotonic() - start < 1.5:
            next(it)
            x = 1.0 + 0.001 * sets
            sub.set_view(camera=rigstream.Camera.look_at((x, 1.0, 6.0), (1.0, 0.8, 0.0)))
            sets += 1
        elapsed = time.monotonic() - start
        # Read on for the server's answers to the last views.
        end = time.monotonic()
        while time.monotonic() - end < 0.5:
            next(it)
        pacer = sub.view_pacer
        assert sets >= 45, sets
        assert pacer.sent <= 10 * elapsed + 2, (pacer.sent, elapsed)
        assert pacer.sent + pacer.coalesced == sets and pacer.pending() is None
        assert list(sub.view_rejections) == []
    client.delete_scene(scene)


@pytest.mark.parametrize("transport", ["grpc", "ws"])
def test_a_camera_turned_away_receives_no_characters_after_the_grace(client, transport):
    """docs/viewer-budgets.md: off-screen characters cost the viewer 0 bytes after the grace
    once they leave the frustum and its 3 m margin (this waits up to 120 ticks)."""
    scene = client.create_scene("py-view-away", VIEW_SCENARIO).id
    with client.subscribe(scene, transport=transport, view=rigstream.View(FACING, BUDGET)) as sub:
        it = iter(sub)
        assert set(_frames(it, 20)[-1].characters) == {0, 1}
        sub.set_view(camera=AWAY)
        frames = []
        while not frames or frames[-1].characters:
            frames.append(next(it))
            assert len(frames) < 120, "characters still streamed 2 s after turning away"
        gone = {c for f in frames for c in f.removed}
        assert gone == {0, 1}
        assert all(not f.characters for f in _frames(it, 30))
        sub.set_view(camera=FACING)
        back = []
        while len(back) < 120 and set(back[-1].characters if back else ()) != {0, 1}:
            back.append(next(it))
        assert set(back[-1].characters) == {0, 1}
        assert list(sub.view_rejections) == []
    client.delete_scene(scene)


def test_async_subscriptions_take_views_and_report_refusals(server):
    async def run(transport: str) -> tuple[list[rigstream.ViewRejection], int]:
        async with rigstream.AsyncClient(server["grpc"], server["token"], http=server["http"]) as c:
            scene = (await c.create_scene("async-view", VIEW_SCENARIO)).id
            sub = c.subscribe(scene, transport=transport, view=rigstream.View(FACING, BUDGET))
            async with sub:
                got = 0
                async for f in sub:
                    got += 1
                    if got == 5:
                        sub.set_view(camera=rigstream.Camera(position=(0.0, math.inf, 0.0)))
                    if sub.view_rejections and got > 5 + 20:
                        assert set(f.characters) == {0, 1}
                        break
                    assert got < 400
            await c.delete_scene(scene)
            return list(sub.view_rejections), got

    for transport in ("grpc", "ws"):
        rejections, _ = asyncio.run(run(transport))
        assert [r.field for r in rejections] == ["camera.position.y"], transport


def test_set_view_on_a_grpc_subscribe_stream_says_to_use_watch(client):
    scene = client.create_scene("py-view-subscribe", VIEW_SCENARIO).id
    with (
        client.subscribe(scene) as sub,
        pytest.raises(ValueError, match=r"view= or watch=True"),
    ):
        sub.set_view(rigstream.View(FACING, BUDGET))
    with client.subscribe(scene, watch=True) as sub:
        it = iter(sub)
        _frames(it, 3)
        sub.set_view(rigstream.View(FACING, BUDGET))
        assert set(_frames(it, 30)[-1].characters) == {0, 1}
        assert list(sub.view_rejections) == []
    client.delete_scene(scene)


def test_bake_mocap_retargets_filters_and_stores_a_glb_and_names_a_bad_parameter(
    client, server, tmp_path
):
    by_name = {a.name: a.hash for a in client.list_assets()}
    r = client.bake_mocap(
        by_name["cmu_02_01_walk.bvh"],
        onto=by_name["CesiumMan.glb"],
        filters=[{"kind": "butterworth", "cutoff_hz": 8}, {"kind": "foot_lock"}],
        fmt="glb",
    )
    assert r["asset"]["name"].endswith("-on-CesiumMan-baked.glb")
    assert "baked" in r["asset"]["clips"]
    assert r["retarget"]["directionMaxDeg"] <= 5
    lock = r["filters"][1]["figures"][1]
    assert lock["after"] < lock["before"] and lock["after"] < 0.1
    glb = client.download_asset(r["asset"]["hash"])
    assert glb[:4] == b"glTF"
    with pytest.raises(rigstream.RigstreamError) as e:
        client.bake_mocap(
            by_name["cmu_02_01_walk.bvh"], filters=[{"kind": "butterworth", "cutoff_hz": 90}]
        )
    assert "filters[0].cutoff_hz = 90" in str(e.value)
    # The example does the same from the command line.
    out = tmp_path / "walk.glb"
    run = subprocess.run(
        [
            sys.executable,
            str(ROOT / "clients/python/examples/bake_take.py"),
            server["grpc"],
            server["token"],
            "--http",
            server["http"],
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    assert "foot_lock" in run.stdout and out.read_bytes()[:4] == b"glTF"


CMU_WALK = ROOT / "assets/cmu_02_01_walk.bvh"
# The bundled copy of the same file is stored at this scale (a hash has one scale).
CMU_SCALE = 0.0564


def _serve(data: Path, config: Path | None = None) -> tuple[subprocess.Popen, dict]:
    env = {**os.environ, "RIGSTREAM_LOG": "warn"}
    if config is not None:
        env["RIGSTREAM_CONFIG"] = str(config)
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
        env=env,
    )
    line = json.loads(proc.stdout.readline())
    assert line["event"] == "listening"
    token = (data / "admin-token").read_text().strip()
    return proc, {"grpc": line["grpc"], "http": line["http"], "token": token}


def _metric(http: str, name: str) -> float:
    with urllib.request.urlopen(f"http://{http}/metrics", timeout=10) as r:
        text = r.read().decode()
    for line in text.splitlines():
        if line.startswith(name + " ") or line.startswith(name + "{"):
            return float(line.rsplit(" ", 1)[1])
    raise AssertionError(f"no metric {name}")


def _live_character(client: rigstream.Client) -> tuple[str, int, list[str]]:
    """A scene ticking at 120 Hz with one character of the CMU walk's skeleton, no clip."""
    info = client.upload_asset("walk.bvh", CMU_WALK.read_bytes(), unit_scale=CMU_SCALE)
    names = [j.name for j in info.proto.skeleton.joints]
    scene = client.create_scene("live", "", tick_rate_hz=120).id
    return scene, client.spawn(scene, info.hash), names


def _assert_rotations_close(got: np.ndarray, want: np.ndarray, what: str) -> None:
    sign = np.sign(np.sum(got * want, axis=1, keepdims=True))
    assert np.abs(got * sign - want).max() < 5e-3, what


def test_a_live_push_is_viewed_recorded_and_replayed_to_the_same_frames(tmp_path):
    """A BVH take pushed at 120 Hz into a character: a subscriber sees each sample's pose;
    the server, killed and restarted, replays the journal's samples to the same ticks (its
    checkpoint digests cover every tick's state, the live pose included, and the latest
    one's poses); and a seek back replays them to the same sample at the same tick."""
    config = tmp_path / "rigstream.toml"
    # No state snapshot during the test: the restart must replay the samples.
    config.write_text("[limits]\nstate_snapshot_every_ticks = 1000000\n")
    data = tmp_path / "data"
    data.mkdir()
    proc, srv = _serve(data, config)
    try:
        with rigstream.Client(srv["grpc"], srv["token"]) as client:
            scene, cid, names = _live_character(client)
            rate, poses = rigstream.bvh_poses(CMU_WALK, names, CMU_SCALE)
            assert rate == pytest.approx(120.0, rel=1e-3)
            poses = poses[:240]
            sub = client.subscribe(scene, profile="exact")
            it = iter(sub)
            frames = [next(it)]
            with client.push_poses(scene, cid, rate_hz=rate) as push:
                period = 1.0 / rate
                t0 = time.perf_counter()
                for i, pose in enumerate(poses):
                    push.send(pose)
                    time.sleep(max(0.0, t0 + (i + 1) * period - time.perf_counter()))
            while frames[-1].live.get(cid, (0, 0))[0] < len(poses):
                frames.append(next(it))
            # Past the next checkpoint (every 60 ticks), so the restart checks a tick after
            # the last sample.
            last_tick = frames[-1].tick
            while frames[-1].tick < last_tick + 70:
                frames.append(next(it))
            sub.close()
            shown = [f for f in frames if cid in f.live and cid in f.characters]
            assert len({f.live[cid][0] for f in shown}) > 0.8 * len(poses)
            for f in shown:
                seq = f.live[cid][0]
                local = f.characters[cid].local
                what = f"tick {f.tick} sample {seq}"
                _assert_rotations_close(local[:, 3:7], poses[seq - 1].rotations, what)
                root = poses[seq - 1].root_translation
                assert np.abs(local[0, 0:3] - root).max() < 2e-3, what
            mark_at = {f.tick: f.live[cid][0] for f in shown}
            live_pose = {f.tick: f.characters[cid].local.copy() for f in shown}
        proc.kill()
        proc.wait(timeout=20)
        proc, srv = _serve(data, config)
        # Restarted with no state snapshot since the scene was made: every sample replayed
        # from the journal, checked against the latest checkpoint's digests.
        assert _metric(srv["http"], "rigstream_state_snapshot_restores_total") == 0
        assert _metric(srv["http"], "rigstream_replayed_ticks_total") >= last_tick
        assert _metric(srv["http"], "rigstream_replay_mismatches_total") == 0
        with rigstream.Client(srv["grpc"], srv["token"]) as client:
            client.pause(scene)
            held = client.state(scene).characters[0].local
            _assert_rotations_close(held[:, 3:7], poses[-1].rotations, "after the restart")
            # A seek back into the take replays the recorded samples up to that tick.
            middle = sorted(mark_at)[len(mark_at) // 2]
            client.seek(scene, middle)
            sub = client.subscribe(scene, profile="exact")
            first = next(iter(sub))
            sub.close()
            assert first.tick == middle
            assert first.live[cid][0] == mark_at[middle]
            # The frame the live stream showed at that tick, to the exact profile's error (a
            # keyframe now, a delta then: each within the codec's bound of the same pose).
            again_pose, then = first.characters[cid].local, live_pose[middle]
            _assert_rotations_close(again_pose[:, 3:7], then[:, 3:7], f"frame at {middle}")
            assert np.abs(again_pose[:, 0:3] - then[:, 0:3]).max() < 2e-3
            local = client.state(scene).characters[0].local
            _assert_rotations_close(
                local[:, 3:7], poses[mark_at[middle] - 1].rotations, f"seek to {middle}"
            )
        proc.terminate()
        assert proc.wait(timeout=20) == 0
        # Restored from the state snapshot written at the stop, whose seek history names
        # the take's journal rows: a seek further back still replays the samples.
        proc, srv = _serve(data, config)
        assert _metric(srv["http"], "rigstream_state_snapshot_restores_total") == 1
        with rigstream.Client(srv["grpc"], srv["token"]) as client:
            quarter = sorted(mark_at)[len(mark_at) // 4]
            client.seek(scene, quarter)
            with client.subscribe(scene, profile="exact") as sub:
                assert next(iter(sub)).live[cid][0] == mark_at[quarter]
            local = client.state(scene).characters[0].local
            _assert_rotations_close(
                local[:, 3:7], poses[mark_at[quarter] - 1].rotations, f"seek to {quarter}"
            )
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def _shown_sample(client: rigstream.Client, scene: str, cid: int) -> int:
    with client.subscribe(scene, profile="preview") as sub:
        return next(iter(sub)).live[cid][0]


def test_bad_live_pushes_are_refused_with_a_reason_and_the_take_is_kept(client):
    scene, cid, names = _live_character(client)
    _, poses = rigstream.bvh_poses(CMU_WALK, names, CMU_SCALE)
    good = poses[0]

    def pushed(*bad: rigstream.LivePose, fast: int = 0) -> rigstream.RigstreamError:
        """Three good samples, then `bad` (or `fast` samples at once); the error raised."""
        push = client.push_poses(scene, cid)
        for _ in range(3):
            push.send(good)
            time.sleep(1 / 120)
        with pytest.raises(rigstream.RigstreamError) as e:
            for p in bad:
                push.send(p)
            for _ in range(fast):
                push.send(good)
            push.close()
        return e.value

    def kept() -> None:
        # The three good samples of the refused stream are recorded and shown.
        deadline = time.monotonic() + 5
        while _shown_sample(client, scene, cid) != 3:
            assert time.monotonic() < deadline, "the take before the refusal is kept"

    nan = good.rotations.copy()
    nan[5, 2] = np.nan
    e = pushed(rigstream.LivePose(nan, good.root_translation))
    assert e.status == "INVALID_ARGUMENT" and "samples[0].rotations[22] is NaN" in e.message
    kept()
    e = pushed(rigstream.LivePose(good.rotations[:-1], None))
    assert e.status == "INVALID_ARGUMENT"
    assert f"the character's {len(names)} joints need {4 * len(names)}" in e.message
    kept()
    e = pushed(rigstream.LivePose(np.zeros_like(good.rotations), None))
    assert "rotation is zero" in e.message
    kept()
    huge = good.rotations.copy()
    huge[3] = 1e30
    e = pushed(rigstream.LivePose(huge, None))
    assert "joint 3's rotation is zero or huge" in e.message
    kept()
    e = pushed(rigstream.LivePose(good.rotations, np.array([2e4, 0.0, 0.0], np.float32)))
    assert "root_translation must be finite and within" in e.message
    kept()
    # Far faster than the limit, and more than the client's queue holds: refused, not stuck.
    e = pushed(fast=600)
    assert e.status == "RESOURCE_EXHAUSTED" and "live_samples_per_s" in e.message
    time.sleep(0.5)
    # A take ended by its stream goes back to the controller: frames no longer mark it.
    push = client.push_poses(scene, cid)
    push.send(good)
    push.close(end_take=True)
    deadline = time.monotonic() + 5
    while True:
        with client.subscribe(scene, profile="preview") as sub:
            if cid not in next(iter(sub)).live:
                break
        assert time.monotonic() < deadline, "the take ends"
    # A paused scene's pushes wait for its next step (at most 256 samples of a character).
    client.pause(scene)
    with client.push_poses(scene, cid) as p:
        p.send(good)
    client.step(scene, 1)
    assert _shown_sample(client, scene, cid) == 1
    client.pause(scene, False)
    # The take is stored at one unit scale (as is the bundled copy): one hash, one scale.
    with pytest.raises(rigstream.InvalidArgumentError, match=r"with unit_scale 0\.0564"):
        client.upload_asset("walk.bvh", CMU_WALK.read_bytes(), unit_scale=0.056444)
    # Malformed bytes where a message should be.
    call = client._channel.stream_unary(
        "/rigstream.v1.LiveService/PushPoses",
        request_serializer=lambda b: b,
        response_deserializer=lambda b: b,
    )
    with pytest.raises(grpc.RpcError) as rpc:
        call(iter([b"\x0a\xff\xff\xff"]), metadata=client._metadata)
    assert rpc.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "does not decode" in rpc.value.details()
    # A bad filter parameter is named; so is a character the scene does not have.
    bad_filter = rigstream.live_filter("butterworth", cutoff_hz=90.0)
    with pytest.raises(rigstream.InvalidArgumentError, match=r"start\.filter\.cutoff_hz = 90"):
        client.push_poses(scene, cid, filter=bad_filter).close()
    with pytest.raises(rigstream.NotFoundError, match="no character 99"):
        client.push_poses(scene, 99).close()
    client.delete_scene(scene)


def test_live_takes_count_against_the_tenants_journal_bytes(tmp_path):
    config = tmp_path / "rigstream.toml"
    config.write_text("[limits]\nlive_journal_bytes_per_tenant = 40000\n")
    data = tmp_path / "data"
    data.mkdir()
    proc, srv = _serve(data, config)
    try:
        with rigstream.Client(srv["grpc"], srv["token"]) as client:
            scene, cid, names = _live_character(client)
            _, poses = rigstream.bvh_poses(CMU_WALK, names, CMU_SCALE)
            push = client.push_poses(scene, cid)
            with pytest.raises(rigstream.ResourceExhaustedError) as e:
                for p in poses[:200]:
                    push.send(p)
                    time.sleep(1 / 100)
                push.close()
            assert "live_journal_bytes_per_tenant (40000)" in e.value.message
            sent = push.sequence
            # A sample is about 700 bytes here: the quota held some tens of them.
            assert 20 < sent < 100
            # Deleting the scene frees its takes' bytes.
            client.delete_scene(scene)
            scene, cid, _ = _live_character(client)
            with client.push_poses(scene, cid) as again:
                again.send(poses[0])
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def test_the_push_example_streams_a_bvh_as_live_and_reports_latency_and_filter_lag(server):
    run = subprocess.run(
        [
            sys.executable,
            str(EXAMPLES / "push_live_take.py"),
            server["grpc"],
            server["token"],
            "--frames",
            "120",
            "--filter",
            "butterworth",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert out["pushed"] == 120 and out["shown"] > 60
    assert 0 < out["latency_ms"]["p50"] <= out["latency_ms"]["p99"] <= out["latency_ms"]["max"]
    # A 6 Hz low-pass lags the raw take by a few samples.
    assert 2 <= out["filter_lag_samples"] <= 10


def test_a_live_push_over_websocket_is_acknowledged_shown_and_refused_with_a_close_code(
    client, server
):
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    from rigstream.v1 import live_pb2

    scene, cid, names = _live_character(client)
    _, poses = rigstream.bvh_poses(CMU_WALK, names, CMU_SCALE)
    url = f"ws://{server['http']}/v1/scenes/{scene}/live"
    auth = {"Authorization": f"Bearer {server['token']}"}
    first = rigstream.live.push_request(scene, cid, 120.0)
    with connect(url, additional_headers=auth) as ws:
        ws.send(first.SerializeToString())
        assert live_pb2.PushPosesResponse.FromString(ws.recv(timeout=10)).samples == 0
        for i, p in enumerate(poses[:30]):
            m = live_pb2.PushPosesRequest(samples=[rigstream.live.sample_message(i + 1, p, 0)])
            ws.send(m.SerializeToString())
            ack = live_pb2.PushPosesResponse.FromString(ws.recv(timeout=10))
            assert (ack.samples, ack.last_sequence) == (i + 1, i + 1)
            time.sleep(1 / 120)
        # A NaN closes the socket with 4400 and the field; what came before is kept.
        bad = rigstream.live.sample_message(31, poses[30], 0)
        bad.rotations[2] = math.nan
        ws.send(live_pb2.PushPosesRequest(samples=[bad]).SerializeToString())
        with pytest.raises(ConnectionClosed) as closed:
            ws.recv(timeout=10)
    assert closed.value.rcvd.code == 4400
    assert "samples[0].rotations[2] is NaN" in closed.value.rcvd.reason
    assert _shown_sample(client, scene, cid) == 30
    with connect(url, additional_headers=auth) as ws:
        ws.send("hello")
        with pytest.raises(ConnectionClosed) as closed:
            ws.recv(timeout=10)
    assert closed.value.rcvd.code == 1002
    client.delete_scene(scene)
