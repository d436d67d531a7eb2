"""What the control calls return: dataclasses whose fields read like the proto fields
(``scene.id``, ``ack.journal_seq``) with poses as numpy transform rows (``poses.py``'s layout:
translation xyz, rotation xyzw, scale xyz). Each keeps the protobuf message it was read from
as ``.proto``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rigstream.poses import Skeleton, transform_row
from rigstream.v1 import control_pb2, render_pb2

_SCOPE_NAMES = {
    control_pb2.SCOPE_VIEW: "view",
    control_pb2.SCOPE_CONTROL: "control",
    control_pb2.SCOPE_ADMIN: "admin",
}


@dataclass(frozen=True)
class Scene:
    """A scene: a world of characters on a fixed tick (``CreateScene``, ``GetScene``,
    ``ListScenes``)."""

    id: str
    name: str
    tick_rate_hz: int
    #: The scene's current tick when the call answered.
    tick: int
    paused: bool
    character_count: int
    proto: control_pb2.Scene = field(repr=False, compare=False)

    @staticmethod
    def from_proto(m: control_pb2.Scene) -> Scene:
        """Reads a wire ``Scene``."""
        return Scene(
            id=m.id,
            name=m.name,
            tick_rate_hz=m.tick_rate_hz,
            tick=m.tick,
            paused=m.paused,
            character_count=m.character_count,
            proto=m,
        )


@dataclass(frozen=True)
class Ack:
    """A change's acknowledgement: committed to the journal as entry ``journal_seq``, it
    applies at ``tick``."""

    tick: int
    journal_seq: int
    proto: control_pb2.Ack = field(repr=False, compare=False)

    @staticmethod
    def from_proto(m: control_pb2.Ack) -> Ack:
        """Reads a wire ``Ack``."""
        return Ack(tick=m.tick, journal_seq=m.journal_seq, proto=m)


@dataclass(eq=False)
class CharacterState:
    """One character's pose in a :class:`SceneState`, as float32 transform rows."""

    character_id: int
    asset_hash: str
    #: The character's world transform, ``(10,)``.
    world: np.ndarray
    #: Every joint's local transform, ``(joints, 10)``, joints in skeleton order.
    local: np.ndarray
    #: Morph target weights, ``(morph targets,)``.
    morph_weights: np.ndarray
    #: Ragdoll blend weight: 0 animated, 1 physical, between while blending back.
    physics_weight: float
    proto: control_pb2.CharacterState = field(repr=False)

    @staticmethod
    def from_proto(m: control_pb2.CharacterState) -> CharacterState:
        """Reads a wire ``CharacterState``."""
        local = np.array([transform_row(t) for t in m.local], dtype=np.float32).reshape(-1, 10)
        return CharacterState(
            character_id=m.character_id,
            asset_hash=m.asset_hash,
            world=transform_row(m.world),
            local=local,
            morph_weights=np.array(m.morph_weights, dtype=np.float32),
            physics_weight=m.physics_weight,
            proto=m,
        )


@dataclass(eq=False)
class SceneState:
    """A scene's state at a tick (``GetSceneState``): its digest, the replay check, and every
    character's pose."""

    scene_id: str
    tick: int
    #: Hex digest of every character's local pose bits and every event up to ``tick``.
    digest: str
    characters: list[CharacterState]
    #: The scenario's camera at ``tick`` (its ``[[camera]]`` keys), or None without one.
    scenario_camera: render_pb2.Camera | None
    proto: control_pb2.SceneState = field(repr=False)

    @staticmethod
    def from_proto(m: control_pb2.SceneState) -> SceneState:
        """Reads a wire ``SceneState``."""
        return SceneState(
            scene_id=m.scene_id,
            tick=m.tick,
            digest=m.digest,
            characters=[CharacterState.from_proto(c) for c in m.characters],
            scenario_camera=m.scenario_camera if m.HasField("scenario_camera") else None,
            proto=m,
        )

    def character(self, character_id: int) -> CharacterState:
        """The character of that id; ``KeyError`` when the scene has none."""
        for c in self.characters:
            if c.character_id == character_id:
                return c
        have = [c.character_id for c in self.characters]
        raise KeyError(f"no character {character_id} at tick {self.tick} (characters: {have})")


@dataclass(eq=False)
class AssetInfo:
    """What the server knows of a stored asset (``UploadAsset``, ``GetAsset``,
    ``ListAssets``)."""

    #: The content hash that names the asset (``spawn``'s ``asset_hash``).
    hash: str
    name: str
    #: ``glb``, ``gltf`` or ``bvh``.
    format: str
    size_bytes: int
    #: Clip names, in the file's order (a clip is named by name or by index).
    clips: list[str]
    #: The asset's skeleton, skins and morph sets, when the server sent them.
    skeleton: Skeleton | None
    proto: control_pb2.AssetInfo = field(repr=False)

    @staticmethod
    def from_proto(m: control_pb2.AssetInfo) -> AssetInfo:
        """Reads a wire ``AssetInfo``."""
        return AssetInfo(
            hash=m.hash,
            name=m.name,
            format=m.format,
            size_bytes=m.size_bytes,
            clips=list(m.clips),
            skeleton=Skeleton.from_description(m.skeleton) if m.HasField("skeleton") else None,
            proto=m,
        )


@dataclass(frozen=True)
class Tenant:
    """A tenant: the owner of scenes, assets and tokens."""

    id: str
    name: str
    proto: control_pb2.Tenant = field(repr=False, compare=False)

    @staticmethod
    def from_proto(m: control_pb2.Tenant) -> Tenant:
        """Reads a wire ``Tenant``."""
        return Tenant(id=m.id, name=m.name, proto=m)


@dataclass(frozen=True)
class Token:
    """A bearer token; ``secret`` is only filled in the answer that created it."""

    id: str
    tenant_id: str
    #: ``view``, ``control`` or ``admin``.
    scopes: tuple[str, ...]
    secret: str = field(repr=False)
    proto: control_pb2.Token = field(repr=False, compare=False)

    @staticmethod
    def from_proto(m: control_pb2.Token) -> Token:
        """Reads a wire ``Token``."""
        return Token(
            id=m.id,
            tenant_id=m.tenant_id,
            scopes=tuple(_SCOPE_NAMES.get(s, str(s)) for s in m.scopes),
            secret=m.secret,
            proto=m,
        )


@dataclass(frozen=True)
class Ticket:
    """A short-lived, single-use WebSocket ticket for a browser (it cannot set headers)."""

    ticket: str
    expires_unix_ns: int
    proto: control_pb2.Ticket = field(repr=False, compare=False)

    @staticmethod
    def from_proto(m: control_pb2.Ticket) -> Ticket:
        """Reads a wire ``Ticket``."""
        return Ticket(ticket=m.ticket, expires_unix_ns=m.expires_unix_ns, proto=m)
