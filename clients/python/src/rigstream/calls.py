"""The control calls as data: each function builds a :class:`Call` (the ``ControlService``
method, its request and how to read its answer), which :class:`rigstream.Client` runs
blocking and :class:`rigstream.AsyncClient` awaits, so the two clients cannot drift apart.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from google.protobuf.message import Message

from rigstream.commands import CommandLike, commands
from rigstream.errors import NotFoundError
from rigstream.results import Ack, AssetInfo, Scene, SceneState, Tenant, Ticket, Token
from rigstream.v1 import control_pb2

T = TypeVar("T")

_SCOPES = {
    "view": control_pb2.SCOPE_VIEW,
    "control": control_pb2.SCOPE_CONTROL,
    "admin": control_pb2.SCOPE_ADMIN,
}


@dataclass(frozen=True)
class Call(Generic[T]):
    """One unary ``ControlService`` call: ``result(answer)`` is what the client returns."""

    method: str
    request: Message
    result: Callable[[Any], T]


def create_scene(name: str, scenario: str, tick_rate_hz: int, idempotency_key: str) -> Call[Scene]:
    """``CreateScene``."""
    req = control_pb2.CreateSceneRequest(
        name=name, scenario=scenario, tick_rate_hz=tick_rate_hz, idempotency_key=idempotency_key
    )
    return Call("CreateScene", req, Scene.from_proto)


def list_scenes() -> Call[list[Scene]]:
    """``ListScenes``."""
    return Call(
        "ListScenes",
        control_pb2.ListScenesRequest(),
        lambda r: [Scene.from_proto(s) for s in r.scenes],
    )


def get_scene(scene_id: str) -> Call[Scene]:
    """``GetScene``."""
    return Call("GetScene", control_pb2.SceneRef(scene_id=scene_id), Scene.from_proto)


def delete_scene(scene_id: str) -> Call[Ack]:
    """``DeleteScene``."""
    return Call("DeleteScene", control_pb2.SceneRef(scene_id=scene_id), Ack.from_proto)


def control_scene(scene_id: str, **action: Any) -> Call[Ack]:
    """``ControlScene`` with one action: ``pause``, ``step``, ``seek_tick`` or
    ``tick_rate_hz``."""
    req = control_pb2.SceneControlRequest(scene_id=scene_id, **action)
    return Call("ControlScene", req, Ack.from_proto)


def state(scene_id: str, tick: int) -> Call[SceneState]:
    """``GetSceneState``."""
    req = control_pb2.SceneRef(scene_id=scene_id, tick=tick)
    return Call("GetSceneState", req, SceneState.from_proto)


def spawn(
    scene_id: str, asset_hash: str, clip: str, position: tuple[float, float, float]
) -> Call[int]:
    """``SpawnCharacter``; the result is the new character's id."""
    req = control_pb2.SpawnCharacterRequest(scene_id=scene_id, asset_hash=asset_hash, clip=clip)
    req.world.translation.x, req.world.translation.y, req.world.translation.z = position
    return Call("SpawnCharacter", req, lambda r: r.character_id)


def despawn(scene_id: str, character_id: int) -> Call[Ack]:
    """``DespawnCharacter``."""
    req = control_pb2.DespawnCharacterRequest(scene_id=scene_id, character_id=character_id)
    return Call("DespawnCharacter", req, Ack.from_proto)


def send_commands(
    scene_id: str,
    cs: CommandLike | Iterable[CommandLike],
    at_tick: int,
    idempotency_key: str,
) -> Call[Ack]:
    """``SendCommands``; dicts are read by :func:`rigstream.commands.command`."""
    req = control_pb2.CommandRequest(
        scene_id=scene_id, commands=commands(cs), at_tick=at_tick, idempotency_key=idempotency_key
    )
    return Call("SendCommands", req, Ack.from_proto)


def run_scenario(scene_id: str, scenario: str) -> Call[Ack]:
    """``RunScenario``."""
    req = control_pb2.RunScenarioRequest(scene_id=scene_id, scenario=scenario)
    return Call("RunScenario", req, Ack.from_proto)


def upload_asset(name: str, data: bytes, unit_scale: float) -> Call[AssetInfo]:
    """``UploadAsset``."""
    req = control_pb2.UploadAssetRequest(name=name, data=data, unit_scale=unit_scale)
    return Call("UploadAsset", req, AssetInfo.from_proto)


def get_asset(asset_hash: str) -> Call[AssetInfo]:
    """``GetAsset``."""
    return Call("GetAsset", control_pb2.AssetRef(hash=asset_hash), AssetInfo.from_proto)


def list_assets() -> Call[list[AssetInfo]]:
    """``ListAssets``."""
    return Call(
        "ListAssets",
        control_pb2.ListAssetsRequest(),
        lambda r: [AssetInfo.from_proto(a) for a in r.assets],
    )


def create_tenant(name: str) -> Call[Tenant]:
    """``CreateTenant``."""
    return Call("CreateTenant", control_pb2.CreateTenantRequest(name=name), Tenant.from_proto)


def create_token(tenant_id: str, scope: str) -> Call[Token]:
    """``CreateToken`` with one scope: ``view``, ``control`` or ``admin``."""
    if scope not in _SCOPES:
        raise ValueError(f"scope must be one of {list(_SCOPES)}, got {scope!r}")
    req = control_pb2.CreateTokenRequest(tenant_id=tenant_id, scopes=[_SCOPES[scope]])
    return Call("CreateToken", req, Token.from_proto)


def create_ticket(scene_id: str) -> Call[Ticket]:
    """``CreateTicket``."""
    req = control_pb2.CreateTicketRequest(scene_id=scene_id)
    return Call("CreateTicket", req, Ticket.from_proto)


def find_scene(name: str) -> Call[Scene]:
    """``ListScenes``, answered with the first scene called ``name`` (in the server's order);
    :class:`rigstream.NotFoundError`, listing the scenes there are, when none is."""

    def pick(r: control_pb2.ListScenesResponse) -> Scene:
        for s in r.scenes:
            if s.name == name:
                return Scene.from_proto(s)
        have = ", ".join(f"{s.name!r} ({s.id})" for s in r.scenes) or "none"
        raise NotFoundError("NOT_FOUND", f"no scene named {name!r}; the scenes are: {have}")

    return Call("ListScenes", control_pb2.ListScenesRequest(), pick)
