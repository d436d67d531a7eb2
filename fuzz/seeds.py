"""Writes the hand-made seeds of the message targets: `corpus/client_message/`,
`corpus/grpc_request/` and `corpus/json_body/` (`seed_*` files; inputs the fuzzer found keep
other names). Each request type gets a plain message, and messages with the values a hostile
client sends: NaN and infinite floats, 1e38 magnitudes, zero quaternions, unknown enum
values, names the asset lacks.

    PYTHONPATH=clients/python/src .venv/bin/python fuzz/seeds.py
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from rigstream.v1 import control_pb2 as c
from rigstream.v1 import live_pb2 as lv
from rigstream.v1 import render_pb2 as r
from rigstream.v1 import stream_pb2 as s
from rigstream.v1 import types_pb2 as t

CORPUS = Path(__file__).resolve().parent / "corpus"
NAN, INF = math.nan, math.inf

# The order of `grpc_request`'s table in fuzz/src/requests.rs: the first byte picks the type.
GRPC_TYPES = [
    "CreateSceneRequest",
    "ListScenesRequest",
    "SceneRef",
    "SceneControlRequest",
    "SpawnCharacterRequest",
    "DespawnCharacterRequest",
    "CommandRequest",
    "RunScenarioRequest",
    "UploadAssetRequest",
    "AssetRef",
    "ListAssetsRequest",
    "CreateTenantRequest",
    "CreateTokenRequest",
    "CreateTicketRequest",
    "SubscribeRequest",
    "RenderRequest",
    "PushPosesRequest",
]


def vec(x: float, y: float, z: float) -> t.Vec3:
    return t.Vec3(x=x, y=y, z=z)


def commands() -> list[c.Command]:
    """One command per op on the Fox, then the hostile values."""
    cmds = [
        c.Command(play=c.Play(clip="Walk", fade_in_s=0.2, easing=2, loop_mode=3)),
        c.Command(crossfade=c.Crossfade(clip="Run", duration_s=0.5, easing=17)),
        c.Command(queue=c.Queue(clip="Survey", fade_s=0.1, at_marker="step")),
        c.Command(layer=1, stop=c.Stop(fade_out_s=0.3, easing=32)),
        c.Command(speed=1.5),
        c.Command(seek_s=0.4),
        c.Command(layer=1, layer_weight=c.LayerWeight(weight=0.5, ramp_s=1.0)),
        c.Command(morph_weight=c.MorphWeight(target="0", weight=1.0, ramp_s=0.2)),
        c.Command(ik_target=c.IkTarget(stage="look", target=vec(0, 1, 2), weight=1.0)),
        c.Command(
            world=t.Transform(
                translation=vec(1, 0, 2),
                rotation=t.Quat(x=0, y=0.7071, z=0, w=0.7071),
                scale=vec(1, 1, 1),
            )
        ),
        c.Command(play_space=c.PlaySpace(space="gait", fade_in_s=0.2, x=2.0)),
        c.Command(set_param=c.SetParam(x=1.0, duration_s=0.5)),
    ]
    for action in range(8):
        cmds.append(
            c.Command(
                ragdoll=c.Ragdoll(
                    action=action,
                    joint="b_Head_05",
                    impulse=vec(0, 0, 50),
                    stiffness=1000.0,
                    duration_s=0.5,
                    clip="Survey",
                )
            )
        )
    hostile = [
        c.Command(speed=NAN),
        c.Command(speed=1e38),
        c.Command(seek_s=-INF),
        c.Command(layer=7, play=c.Play(clip="Walk")),
        c.Command(play=c.Play(clip="nope", easing=99, loop_mode=-1)),
        c.Command(play=c.Play(clip="99999")),
        c.Command(morph_weight=c.MorphWeight(target="x", weight=1e38)),
        c.Command(world=t.Transform(rotation=t.Quat(x=0, y=0, z=0, w=0))),
        c.Command(world=t.Transform(rotation=t.Quat(x=1e38, y=1e38, z=0, w=0))),
        c.Command(
            world=t.Transform(
                translation=vec(3e38, NAN, -INF), scale=vec(1e38, 0, -1e-9)
            )
        ),
        c.Command(
            ik_target=c.IkTarget(stage="look", target=vec(1e30, 0, 0), weight=NAN)
        ),
        c.Command(ragdoll=c.Ragdoll(action=4, stiffness=-1.0, damping=NAN)),
        c.Command(
            ragdoll=c.Ragdoll(
                action=6, joint="b_Head_05", impulse=vec(1e38, 1e38, 1e38)
            )
        ),
        c.Command(ragdoll=c.Ragdoll(action=99)),
        c.Command(),
    ]
    return cmds + hostile


def views() -> list[s.View]:
    """A view in range, and one with every field out of it."""
    ok = s.ViewCamera(
        position=vec(0, 1.6, 5),
        orientation=t.Quat(x=0, y=0, z=0, w=1),
        vfov_rad=0.8,
        viewport_height_px=720,
    )
    bad = s.ViewCamera(
        position=vec(NAN, 1e7, -INF),
        orientation=t.Quat(x=0, y=0, z=0, w=0),
        vfov_rad=4.0,
        viewport_height_px=0,
    )
    return [
        s.View(camera=ok, budget_bytes_per_s=100_000),
        s.View(camera=bad, budget_bytes_per_s=4294967295),
    ]


def grpc_messages() -> dict[str, list]:
    cmds = commands()
    return {
        "CreateSceneRequest": [
            c.CreateSceneRequest(name="a", tick_rate_hz=60),
            c.CreateSceneRequest(
                name="b",
                scenario='[[asset]]\nname = "fox"\nfile = "Fox.glb"\n\n[[character]]\nname = "f"\nasset = "fox"\nclip = "Walk"\n',
            ),
        ],
        "ListScenesRequest": [c.ListScenesRequest()],
        "SceneRef": [c.SceneRef(scene_id="s" * 300)],
        "SceneControlRequest": [
            c.SceneControlRequest(scene_id="s", pause=True),
            c.SceneControlRequest(scene_id="s", step=4294967295),
            c.SceneControlRequest(scene_id="s", seek_tick=18446744073709551615),
            c.SceneControlRequest(scene_id="s", tick_rate_hz=0),
        ],
        "SpawnCharacterRequest": [
            c.SpawnCharacterRequest(
                asset_hash="ab" * 32,
                clip="Walk",
                world=t.Transform(translation=vec(1, 0, 1)),
            ),
            c.SpawnCharacterRequest(
                asset_hash="x",
                clip="nope",
                world=t.Transform(translation=vec(NAN, INF, 1e39), rotation=t.Quat()),
            ),
        ],
        "DespawnCharacterRequest": [
            c.DespawnCharacterRequest(scene_id="s", character_id=18446744073709551615)
        ],
        "CommandRequest": [
            c.CommandRequest(scene_id="s", commands=cmds[:20], at_tick=10)
        ]
        + [c.CommandRequest(scene_id="s", commands=[x]) for x in cmds[20:]],
        "RunScenarioRequest": [
            c.RunScenarioRequest(scene_id="s", scenario="tick_rate = 30\n")
        ],
        "UploadAssetRequest": [
            c.UploadAssetRequest(name="a.bvh", data=b"HIERARCHY\n", unit_scale=NAN)
        ],
        "AssetRef": [c.AssetRef(hash="../../etc/passwd")],
        "ListAssetsRequest": [c.ListAssetsRequest()],
        "CreateTenantRequest": [c.CreateTenantRequest(name="t")],
        "CreateTokenRequest": [c.CreateTokenRequest(tenant_id="t")],
        "CreateTicketRequest": [c.CreateTicketRequest(scene_id="s")],
        "SubscribeRequest": [
            s.SubscribeRequest(
                scene_id="s",
                rate_divisor=2,
                profile=1,
                joints=["b_Head_05"],
                events=True,
            ),
            s.SubscribeRequest(
                scene_id="s",
                character_ids=list(range(50)),
                interest=s.Sphere(center=vec(NAN, 0, 0), radius=-INF),
                rate_divisor=5,
                profile=99,
            ),
        ],
        "RenderRequest": [
            r.RenderRequest(scene_id="s", width=64, height=48, format=2, quality=101),
            r.RenderRequest(
                scene_id="s",
                width=4294967295,
                camera=r.Camera(
                    position=vec(NAN, 0, 0), target=vec(0, 0, 0), fov_y_deg=INF
                ),
            ),
        ],
        "PushPosesRequest": [
            lv.PushPosesRequest(
                scene_id="s",
                character_id=1,
                start=lv.LiveStart(
                    rate_hz=120,
                    filter=lv.LiveFilter(
                        butterworth=lv.LiveButterworth(cutoff_hz=6, order=4)
                    ),
                    root_joint="b_Root_00",
                ),
                samples=[lv.LiveSample(sequence=1, rotations=[0, 0, 0, 1] * 24)],
            ),
            lv.PushPosesRequest(
                start=lv.LiveStart(
                    rate_hz=INF,
                    filter=lv.LiveFilter(
                        one_euro=lv.LiveOneEuro(min_cutoff_hz=NAN, beta=1e38)
                    ),
                    root_joint="nope",
                ),
                samples=[
                    lv.LiveSample(
                        sequence=0, rotations=[NAN, 0, 0, 1], root_translation=[INF]
                    ),
                    lv.LiveSample(sequence=2, rotations=[0, 0, 0, 0] * 24),
                    lv.LiveSample(
                        sequence=3, rotations=[1e38] * 96, root_translation=[1, 2]
                    ),
                ],
            ),
        ],
    }


def json_bodies() -> dict[str, list[str]]:
    """Proto3 JSON bodies of the HTTP routes (NaN and Infinity are strings in proto3 JSON)."""
    cmd = {
        "characterId": "1",
        "play": {"clip": "Walk", "fadeInS": 0.2, "easing": "EASING_SMOOTHSTEP"},
    }
    return {
        "CreateSceneRequest": [
            json.dumps({"name": "a", "tickRateHz": 60}),
            json.dumps({"name": "b", "scenario": "tick_rate = 30\n", "unknown": 1}),
            '{"name": ',
        ],
        "SceneControlRequest": [
            json.dumps({"step": 100000}),
            json.dumps({"seekTick": "18446744073709551616"}),
        ],
        "SpawnCharacterRequest": [
            json.dumps(
                {
                    "assetHash": "ab",
                    "clip": "Walk",
                    "world": {"translation": {"x": 1, "y": 0, "z": 2}},
                }
            ),
            json.dumps(
                {
                    "world": {
                        "translation": {"x": "NaN", "y": "Infinity", "z": 1e39},
                        "rotation": {},
                    }
                }
            ),
        ],
        "CommandRequest": [
            json.dumps({"commands": [cmd], "atTick": "10"}),
            json.dumps(
                {
                    "commands": [
                        {"characterId": "0", "speed": "NaN"},
                        {"morphWeight": {"weight": 1e38}},
                    ]
                }
            ),
            json.dumps(
                {
                    "commands": [
                        {"world": {"rotation": {"x": 1e38, "y": 1e38, "z": 0, "w": 0}}}
                    ]
                }
            ),
            json.dumps(
                {
                    "commands": [
                        {
                            "ragdoll": {
                                "action": "ACTION_IMPULSE",
                                "joint": "b_Head_05",
                                "impulse": {"z": 50},
                            }
                        }
                    ]
                }
            ),
            json.dumps(
                {
                    "commands": [
                        {
                            "play": {
                                "clip": "Walk",
                                "easing": 1234,
                                "loopMode": "LOOP_MODE_NOPE",
                            }
                        }
                    ]
                }
            ),
        ],
        "RunScenarioRequest": [
            json.dumps({"scenario": '[[asset]]\nname = "fox"\nfile = "Fox.glb"\n'})
        ],
        "CreateTenantRequest": [
            json.dumps({"name": "t", "quota": {}}),
            json.dumps({"name": "x" * 5000}),
        ],
        "CreateTokenRequest": [
            json.dumps({"scopes": ["SCOPE_ADMIN"]}),
            "[]",
            "null",
            '"x"',
            "1e999",
        ],
    }


def write(folder: str, name: str, data: bytes) -> None:
    d = CORPUS / folder
    d.mkdir(parents=True, exist_ok=True)
    (d / f"seed_{name}").write_bytes(data)


def main() -> None:
    for ty, msgs in grpc_messages().items():
        pick = bytes([GRPC_TYPES.index(ty)])
        for i, m in enumerate(msgs):
            write("grpc_request", f"{ty}_{i}", pick + m.SerializeToString())
    subs = grpc_messages()["SubscribeRequest"]
    for i, m in enumerate(subs):
        write(
            "client_message",
            f"subscribe_{i}",
            s.ClientMessage(subscribe=m).SerializeToString(),
        )
    write(
        "client_message",
        "resync",
        s.ClientMessage(resync=s.Resync()).SerializeToString(),
    )
    for i, v in enumerate(views()):
        write(
            "client_message", f"view_{i}", s.ClientMessage(view=v).SerializeToString()
        )
        sub = s.SubscribeRequest(scene_id="s", view=v)
        write(
            "client_message",
            f"subscribe_view_{i}",
            s.ClientMessage(subscribe=sub).SerializeToString(),
        )
    write("client_message", "empty", b"")
    write("client_message", "truncated_varint", b"\x0a\xff\xff\xff\xff")
    write(
        "client_message",
        "unknown_field",
        b"\xf8\x7f\x01" + s.ClientMessage(resync=s.Resync()).SerializeToString(),
    )
    for ty, bodies in json_bodies().items():
        for i, b in enumerate(bodies):
            write("json_body", f"{ty}_{i}", f"{ty}\n{b}".encode())


if __name__ == "__main__":
    main()
