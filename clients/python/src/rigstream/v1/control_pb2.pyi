from rigstream.v1 import render_pb2 as _render_pb2
from rigstream.v1 import skeleton_pb2 as _skeleton_pb2
from rigstream.v1 import types_pb2 as _types_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class SceneStatus(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    SCENE_STATUS_UNSPECIFIED: _ClassVar[SceneStatus]
    SCENE_STATUS_RUNNING: _ClassVar[SceneStatus]
    SCENE_STATUS_DAMAGED: _ClassVar[SceneStatus]

class Easing(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    EASING_UNSPECIFIED: _ClassVar[Easing]
    EASING_LINEAR: _ClassVar[Easing]
    EASING_SMOOTHSTEP: _ClassVar[Easing]
    EASING_QUAD_IN: _ClassVar[Easing]
    EASING_QUAD_OUT: _ClassVar[Easing]
    EASING_QUAD_IN_OUT: _ClassVar[Easing]
    EASING_CUBIC_IN: _ClassVar[Easing]
    EASING_CUBIC_OUT: _ClassVar[Easing]
    EASING_CUBIC_IN_OUT: _ClassVar[Easing]
    EASING_QUART_IN: _ClassVar[Easing]
    EASING_QUART_OUT: _ClassVar[Easing]
    EASING_QUART_IN_OUT: _ClassVar[Easing]
    EASING_QUINT_IN: _ClassVar[Easing]
    EASING_QUINT_OUT: _ClassVar[Easing]
    EASING_QUINT_IN_OUT: _ClassVar[Easing]
    EASING_SINE_IN: _ClassVar[Easing]
    EASING_SINE_OUT: _ClassVar[Easing]
    EASING_SINE_IN_OUT: _ClassVar[Easing]
    EASING_EXPO_IN: _ClassVar[Easing]
    EASING_EXPO_OUT: _ClassVar[Easing]
    EASING_EXPO_IN_OUT: _ClassVar[Easing]
    EASING_CIRC_IN: _ClassVar[Easing]
    EASING_CIRC_OUT: _ClassVar[Easing]
    EASING_CIRC_IN_OUT: _ClassVar[Easing]
    EASING_BACK_IN: _ClassVar[Easing]
    EASING_BACK_OUT: _ClassVar[Easing]
    EASING_BACK_IN_OUT: _ClassVar[Easing]
    EASING_ELASTIC_IN: _ClassVar[Easing]
    EASING_ELASTIC_OUT: _ClassVar[Easing]
    EASING_ELASTIC_IN_OUT: _ClassVar[Easing]
    EASING_BOUNCE_IN: _ClassVar[Easing]
    EASING_BOUNCE_OUT: _ClassVar[Easing]
    EASING_BOUNCE_IN_OUT: _ClassVar[Easing]

class LoopMode(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    LOOP_MODE_UNSPECIFIED: _ClassVar[LoopMode]
    LOOP_MODE_LOOP: _ClassVar[LoopMode]
    LOOP_MODE_ONCE: _ClassVar[LoopMode]
    LOOP_MODE_PING_PONG: _ClassVar[LoopMode]
    LOOP_MODE_CLAMP: _ClassVar[LoopMode]

class Scope(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    SCOPE_UNSPECIFIED: _ClassVar[Scope]
    SCOPE_VIEW: _ClassVar[Scope]
    SCOPE_CONTROL: _ClassVar[Scope]
    SCOPE_ADMIN: _ClassVar[Scope]
SCENE_STATUS_UNSPECIFIED: SceneStatus
SCENE_STATUS_RUNNING: SceneStatus
SCENE_STATUS_DAMAGED: SceneStatus
EASING_UNSPECIFIED: Easing
EASING_LINEAR: Easing
EASING_SMOOTHSTEP: Easing
EASING_QUAD_IN: Easing
EASING_QUAD_OUT: Easing
EASING_QUAD_IN_OUT: Easing
EASING_CUBIC_IN: Easing
EASING_CUBIC_OUT: Easing
EASING_CUBIC_IN_OUT: Easing
EASING_QUART_IN: Easing
EASING_QUART_OUT: Easing
EASING_QUART_IN_OUT: Easing
EASING_QUINT_IN: Easing
EASING_QUINT_OUT: Easing
EASING_QUINT_IN_OUT: Easing
EASING_SINE_IN: Easing
EASING_SINE_OUT: Easing
EASING_SINE_IN_OUT: Easing
EASING_EXPO_IN: Easing
EASING_EXPO_OUT: Easing
EASING_EXPO_IN_OUT: Easing
EASING_CIRC_IN: Easing
EASING_CIRC_OUT: Easing
EASING_CIRC_IN_OUT: Easing
EASING_BACK_IN: Easing
EASING_BACK_OUT: Easing
EASING_BACK_IN_OUT: Easing
EASING_ELASTIC_IN: Easing
EASING_ELASTIC_OUT: Easing
EASING_ELASTIC_IN_OUT: Easing
EASING_BOUNCE_IN: Easing
EASING_BOUNCE_OUT: Easing
EASING_BOUNCE_IN_OUT: Easing
LOOP_MODE_UNSPECIFIED: LoopMode
LOOP_MODE_LOOP: LoopMode
LOOP_MODE_ONCE: LoopMode
LOOP_MODE_PING_PONG: LoopMode
LOOP_MODE_CLAMP: LoopMode
SCOPE_UNSPECIFIED: Scope
SCOPE_VIEW: Scope
SCOPE_CONTROL: Scope
SCOPE_ADMIN: Scope

class Scene(_message.Message):
    __slots__ = ("id", "name", "tick_rate_hz", "tick", "paused", "character_count", "status", "damage_reason")
    ID_FIELD_NUMBER: _ClassVar[int]
    NAME_FIELD_NUMBER: _ClassVar[int]
    TICK_RATE_HZ_FIELD_NUMBER: _ClassVar[int]
    TICK_FIELD_NUMBER: _ClassVar[int]
    PAUSED_FIELD_NUMBER: _ClassVar[int]
    CHARACTER_COUNT_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    DAMAGE_REASON_FIELD_NUMBER: _ClassVar[int]
    id: str
    name: str
    tick_rate_hz: int
    tick: int
    paused: bool
    character_count: int
    status: SceneStatus
    damage_reason: str
    def __init__(self, id: _Optional[str] = ..., name: _Optional[str] = ..., tick_rate_hz: _Optional[int] = ..., tick: _Optional[int] = ..., paused: _Optional[bool] = ..., character_count: _Optional[int] = ..., status: _Optional[_Union[SceneStatus, str]] = ..., damage_reason: _Optional[str] = ...) -> None: ...

class CreateSceneRequest(_message.Message):
    __slots__ = ("name", "tick_rate_hz", "scenario", "idempotency_key")
    NAME_FIELD_NUMBER: _ClassVar[int]
    TICK_RATE_HZ_FIELD_NUMBER: _ClassVar[int]
    SCENARIO_FIELD_NUMBER: _ClassVar[int]
    IDEMPOTENCY_KEY_FIELD_NUMBER: _ClassVar[int]
    name: str
    tick_rate_hz: int
    scenario: str
    idempotency_key: str
    def __init__(self, name: _Optional[str] = ..., tick_rate_hz: _Optional[int] = ..., scenario: _Optional[str] = ..., idempotency_key: _Optional[str] = ...) -> None: ...

class ListScenesRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class ListScenesResponse(_message.Message):
    __slots__ = ("scenes",)
    SCENES_FIELD_NUMBER: _ClassVar[int]
    scenes: _containers.RepeatedCompositeFieldContainer[Scene]
    def __init__(self, scenes: _Optional[_Iterable[_Union[Scene, _Mapping]]] = ...) -> None: ...

class SceneRef(_message.Message):
    __slots__ = ("scene_id", "tick")
    SCENE_ID_FIELD_NUMBER: _ClassVar[int]
    TICK_FIELD_NUMBER: _ClassVar[int]
    scene_id: str
    tick: int
    def __init__(self, scene_id: _Optional[str] = ..., tick: _Optional[int] = ...) -> None: ...

class SceneControlRequest(_message.Message):
    __slots__ = ("scene_id", "pause", "step", "seek_tick", "tick_rate_hz", "idempotency_key")
    SCENE_ID_FIELD_NUMBER: _ClassVar[int]
    PAUSE_FIELD_NUMBER: _ClassVar[int]
    STEP_FIELD_NUMBER: _ClassVar[int]
    SEEK_TICK_FIELD_NUMBER: _ClassVar[int]
    TICK_RATE_HZ_FIELD_NUMBER: _ClassVar[int]
    IDEMPOTENCY_KEY_FIELD_NUMBER: _ClassVar[int]
    scene_id: str
    pause: bool
    step: int
    seek_tick: int
    tick_rate_hz: int
    idempotency_key: str
    def __init__(self, scene_id: _Optional[str] = ..., pause: _Optional[bool] = ..., step: _Optional[int] = ..., seek_tick: _Optional[int] = ..., tick_rate_hz: _Optional[int] = ..., idempotency_key: _Optional[str] = ...) -> None: ...

class Ack(_message.Message):
    __slots__ = ("tick", "journal_seq")
    TICK_FIELD_NUMBER: _ClassVar[int]
    JOURNAL_SEQ_FIELD_NUMBER: _ClassVar[int]
    tick: int
    journal_seq: int
    def __init__(self, tick: _Optional[int] = ..., journal_seq: _Optional[int] = ...) -> None: ...

class SceneState(_message.Message):
    __slots__ = ("scene_id", "tick", "digest", "characters", "scenario_camera")
    SCENE_ID_FIELD_NUMBER: _ClassVar[int]
    TICK_FIELD_NUMBER: _ClassVar[int]
    DIGEST_FIELD_NUMBER: _ClassVar[int]
    CHARACTERS_FIELD_NUMBER: _ClassVar[int]
    SCENARIO_CAMERA_FIELD_NUMBER: _ClassVar[int]
    scene_id: str
    tick: int
    digest: str
    characters: _containers.RepeatedCompositeFieldContainer[CharacterState]
    scenario_camera: _render_pb2.Camera
    def __init__(self, scene_id: _Optional[str] = ..., tick: _Optional[int] = ..., digest: _Optional[str] = ..., characters: _Optional[_Iterable[_Union[CharacterState, _Mapping]]] = ..., scenario_camera: _Optional[_Union[_render_pb2.Camera, _Mapping]] = ...) -> None: ...

class CharacterState(_message.Message):
    __slots__ = ("character_id", "asset_hash", "world", "local", "morph_weights", "physics_weight", "name")
    CHARACTER_ID_FIELD_NUMBER: _ClassVar[int]
    ASSET_HASH_FIELD_NUMBER: _ClassVar[int]
    WORLD_FIELD_NUMBER: _ClassVar[int]
    LOCAL_FIELD_NUMBER: _ClassVar[int]
    MORPH_WEIGHTS_FIELD_NUMBER: _ClassVar[int]
    PHYSICS_WEIGHT_FIELD_NUMBER: _ClassVar[int]
    NAME_FIELD_NUMBER: _ClassVar[int]
    character_id: int
    asset_hash: str
    world: _types_pb2.Transform
    local: _containers.RepeatedCompositeFieldContainer[_types_pb2.Transform]
    morph_weights: _containers.RepeatedScalarFieldContainer[float]
    physics_weight: float
    name: str
    def __init__(self, character_id: _Optional[int] = ..., asset_hash: _Optional[str] = ..., world: _Optional[_Union[_types_pb2.Transform, _Mapping]] = ..., local: _Optional[_Iterable[_Union[_types_pb2.Transform, _Mapping]]] = ..., morph_weights: _Optional[_Iterable[float]] = ..., physics_weight: _Optional[float] = ..., name: _Optional[str] = ...) -> None: ...

class SpawnCharacterRequest(_message.Message):
    __slots__ = ("scene_id", "asset_hash", "world", "clip", "idempotency_key")
    SCENE_ID_FIELD_NUMBER: _ClassVar[int]
    ASSET_HASH_FIELD_NUMBER: _ClassVar[int]
    WORLD_FIELD_NUMBER: _ClassVar[int]
    CLIP_FIELD_NUMBER: _ClassVar[int]
    IDEMPOTENCY_KEY_FIELD_NUMBER: _ClassVar[int]
    scene_id: str
    asset_hash: str
    world: _types_pb2.Transform
    clip: str
    idempotency_key: str
    def __init__(self, scene_id: _Optional[str] = ..., asset_hash: _Optional[str] = ..., world: _Optional[_Union[_types_pb2.Transform, _Mapping]] = ..., clip: _Optional[str] = ..., idempotency_key: _Optional[str] = ...) -> None: ...

class SpawnCharacterResponse(_message.Message):
    __slots__ = ("character_id", "ack")
    CHARACTER_ID_FIELD_NUMBER: _ClassVar[int]
    ACK_FIELD_NUMBER: _ClassVar[int]
    character_id: int
    ack: Ack
    def __init__(self, character_id: _Optional[int] = ..., ack: _Optional[_Union[Ack, _Mapping]] = ...) -> None: ...

class DespawnCharacterRequest(_message.Message):
    __slots__ = ("scene_id", "character_id", "idempotency_key")
    SCENE_ID_FIELD_NUMBER: _ClassVar[int]
    CHARACTER_ID_FIELD_NUMBER: _ClassVar[int]
    IDEMPOTENCY_KEY_FIELD_NUMBER: _ClassVar[int]
    scene_id: str
    character_id: int
    idempotency_key: str
    def __init__(self, scene_id: _Optional[str] = ..., character_id: _Optional[int] = ..., idempotency_key: _Optional[str] = ...) -> None: ...

class Command(_message.Message):
    __slots__ = ("character_id", "layer", "play", "crossfade", "queue", "stop", "speed", "seek_s", "layer_weight", "morph_weight", "ik_target", "world", "play_space", "set_param", "ragdoll")
    CHARACTER_ID_FIELD_NUMBER: _ClassVar[int]
    LAYER_FIELD_NUMBER: _ClassVar[int]
    PLAY_FIELD_NUMBER: _ClassVar[int]
    CROSSFADE_FIELD_NUMBER: _ClassVar[int]
    QUEUE_FIELD_NUMBER: _ClassVar[int]
    STOP_FIELD_NUMBER: _ClassVar[int]
    SPEED_FIELD_NUMBER: _ClassVar[int]
    SEEK_S_FIELD_NUMBER: _ClassVar[int]
    LAYER_WEIGHT_FIELD_NUMBER: _ClassVar[int]
    MORPH_WEIGHT_FIELD_NUMBER: _ClassVar[int]
    IK_TARGET_FIELD_NUMBER: _ClassVar[int]
    WORLD_FIELD_NUMBER: _ClassVar[int]
    PLAY_SPACE_FIELD_NUMBER: _ClassVar[int]
    SET_PARAM_FIELD_NUMBER: _ClassVar[int]
    RAGDOLL_FIELD_NUMBER: _ClassVar[int]
    character_id: int
    layer: int
    play: Play
    crossfade: Crossfade
    queue: Queue
    stop: Stop
    speed: float
    seek_s: float
    layer_weight: LayerWeight
    morph_weight: MorphWeight
    ik_target: IkTarget
    world: _types_pb2.Transform
    play_space: PlaySpace
    set_param: SetParam
    ragdoll: Ragdoll
    def __init__(self, character_id: _Optional[int] = ..., layer: _Optional[int] = ..., play: _Optional[_Union[Play, _Mapping]] = ..., crossfade: _Optional[_Union[Crossfade, _Mapping]] = ..., queue: _Optional[_Union[Queue, _Mapping]] = ..., stop: _Optional[_Union[Stop, _Mapping]] = ..., speed: _Optional[float] = ..., seek_s: _Optional[float] = ..., layer_weight: _Optional[_Union[LayerWeight, _Mapping]] = ..., morph_weight: _Optional[_Union[MorphWeight, _Mapping]] = ..., ik_target: _Optional[_Union[IkTarget, _Mapping]] = ..., world: _Optional[_Union[_types_pb2.Transform, _Mapping]] = ..., play_space: _Optional[_Union[PlaySpace, _Mapping]] = ..., set_param: _Optional[_Union[SetParam, _Mapping]] = ..., ragdoll: _Optional[_Union[Ragdoll, _Mapping]] = ...) -> None: ...

class Ragdoll(_message.Message):
    __slots__ = ("action", "joint", "impulse", "stiffness", "damping", "duration_s", "clip", "clip_down")
    class Action(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
        __slots__ = ()
        ACTION_UNSPECIFIED: _ClassVar[Ragdoll.Action]
        ACTION_ANIMATE: _ClassVar[Ragdoll.Action]
        ACTION_RAGDOLL: _ClassVar[Ragdoll.Action]
        ACTION_PARTIAL: _ClassVar[Ragdoll.Action]
        ACTION_POWER: _ClassVar[Ragdoll.Action]
        ACTION_UNPOWER: _ClassVar[Ragdoll.Action]
        ACTION_IMPULSE: _ClassVar[Ragdoll.Action]
        ACTION_BLEND_BACK: _ClassVar[Ragdoll.Action]
    ACTION_UNSPECIFIED: Ragdoll.Action
    ACTION_ANIMATE: Ragdoll.Action
    ACTION_RAGDOLL: Ragdoll.Action
    ACTION_PARTIAL: Ragdoll.Action
    ACTION_POWER: Ragdoll.Action
    ACTION_UNPOWER: Ragdoll.Action
    ACTION_IMPULSE: Ragdoll.Action
    ACTION_BLEND_BACK: Ragdoll.Action
    ACTION_FIELD_NUMBER: _ClassVar[int]
    JOINT_FIELD_NUMBER: _ClassVar[int]
    IMPULSE_FIELD_NUMBER: _ClassVar[int]
    STIFFNESS_FIELD_NUMBER: _ClassVar[int]
    DAMPING_FIELD_NUMBER: _ClassVar[int]
    DURATION_S_FIELD_NUMBER: _ClassVar[int]
    CLIP_FIELD_NUMBER: _ClassVar[int]
    CLIP_DOWN_FIELD_NUMBER: _ClassVar[int]
    action: Ragdoll.Action
    joint: str
    impulse: _types_pb2.Vec3
    stiffness: float
    damping: float
    duration_s: float
    clip: str
    clip_down: str
    def __init__(self, action: _Optional[_Union[Ragdoll.Action, str]] = ..., joint: _Optional[str] = ..., impulse: _Optional[_Union[_types_pb2.Vec3, _Mapping]] = ..., stiffness: _Optional[float] = ..., damping: _Optional[float] = ..., duration_s: _Optional[float] = ..., clip: _Optional[str] = ..., clip_down: _Optional[str] = ...) -> None: ...

class PlaySpace(_message.Message):
    __slots__ = ("space", "fade_in_s", "easing", "x", "y")
    SPACE_FIELD_NUMBER: _ClassVar[int]
    FADE_IN_S_FIELD_NUMBER: _ClassVar[int]
    EASING_FIELD_NUMBER: _ClassVar[int]
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    space: str
    fade_in_s: float
    easing: Easing
    x: float
    y: float
    def __init__(self, space: _Optional[str] = ..., fade_in_s: _Optional[float] = ..., easing: _Optional[_Union[Easing, str]] = ..., x: _Optional[float] = ..., y: _Optional[float] = ...) -> None: ...

class SetParam(_message.Message):
    __slots__ = ("x", "y", "duration_s", "easing")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    DURATION_S_FIELD_NUMBER: _ClassVar[int]
    EASING_FIELD_NUMBER: _ClassVar[int]
    x: float
    y: float
    duration_s: float
    easing: Easing
    def __init__(self, x: _Optional[float] = ..., y: _Optional[float] = ..., duration_s: _Optional[float] = ..., easing: _Optional[_Union[Easing, str]] = ...) -> None: ...

class Play(_message.Message):
    __slots__ = ("clip", "fade_in_s", "easing", "loop_mode")
    CLIP_FIELD_NUMBER: _ClassVar[int]
    FADE_IN_S_FIELD_NUMBER: _ClassVar[int]
    EASING_FIELD_NUMBER: _ClassVar[int]
    LOOP_MODE_FIELD_NUMBER: _ClassVar[int]
    clip: str
    fade_in_s: float
    easing: Easing
    loop_mode: LoopMode
    def __init__(self, clip: _Optional[str] = ..., fade_in_s: _Optional[float] = ..., easing: _Optional[_Union[Easing, str]] = ..., loop_mode: _Optional[_Union[LoopMode, str]] = ...) -> None: ...

class Crossfade(_message.Message):
    __slots__ = ("clip", "duration_s", "easing", "loop_mode")
    CLIP_FIELD_NUMBER: _ClassVar[int]
    DURATION_S_FIELD_NUMBER: _ClassVar[int]
    EASING_FIELD_NUMBER: _ClassVar[int]
    LOOP_MODE_FIELD_NUMBER: _ClassVar[int]
    clip: str
    duration_s: float
    easing: Easing
    loop_mode: LoopMode
    def __init__(self, clip: _Optional[str] = ..., duration_s: _Optional[float] = ..., easing: _Optional[_Union[Easing, str]] = ..., loop_mode: _Optional[_Union[LoopMode, str]] = ...) -> None: ...

class Queue(_message.Message):
    __slots__ = ("clip", "fade_s", "easing", "at_marker")
    CLIP_FIELD_NUMBER: _ClassVar[int]
    FADE_S_FIELD_NUMBER: _ClassVar[int]
    EASING_FIELD_NUMBER: _ClassVar[int]
    AT_MARKER_FIELD_NUMBER: _ClassVar[int]
    clip: str
    fade_s: float
    easing: Easing
    at_marker: str
    def __init__(self, clip: _Optional[str] = ..., fade_s: _Optional[float] = ..., easing: _Optional[_Union[Easing, str]] = ..., at_marker: _Optional[str] = ...) -> None: ...

class Stop(_message.Message):
    __slots__ = ("fade_out_s", "easing")
    FADE_OUT_S_FIELD_NUMBER: _ClassVar[int]
    EASING_FIELD_NUMBER: _ClassVar[int]
    fade_out_s: float
    easing: Easing
    def __init__(self, fade_out_s: _Optional[float] = ..., easing: _Optional[_Union[Easing, str]] = ...) -> None: ...

class LayerWeight(_message.Message):
    __slots__ = ("weight", "ramp_s", "easing")
    WEIGHT_FIELD_NUMBER: _ClassVar[int]
    RAMP_S_FIELD_NUMBER: _ClassVar[int]
    EASING_FIELD_NUMBER: _ClassVar[int]
    weight: float
    ramp_s: float
    easing: Easing
    def __init__(self, weight: _Optional[float] = ..., ramp_s: _Optional[float] = ..., easing: _Optional[_Union[Easing, str]] = ...) -> None: ...

class MorphWeight(_message.Message):
    __slots__ = ("target", "weight", "ramp_s", "easing")
    TARGET_FIELD_NUMBER: _ClassVar[int]
    WEIGHT_FIELD_NUMBER: _ClassVar[int]
    RAMP_S_FIELD_NUMBER: _ClassVar[int]
    EASING_FIELD_NUMBER: _ClassVar[int]
    target: str
    weight: float
    ramp_s: float
    easing: Easing
    def __init__(self, target: _Optional[str] = ..., weight: _Optional[float] = ..., ramp_s: _Optional[float] = ..., easing: _Optional[_Union[Easing, str]] = ...) -> None: ...

class IkTarget(_message.Message):
    __slots__ = ("stage", "target", "weight")
    STAGE_FIELD_NUMBER: _ClassVar[int]
    TARGET_FIELD_NUMBER: _ClassVar[int]
    WEIGHT_FIELD_NUMBER: _ClassVar[int]
    stage: str
    target: _types_pb2.Vec3
    weight: float
    def __init__(self, stage: _Optional[str] = ..., target: _Optional[_Union[_types_pb2.Vec3, _Mapping]] = ..., weight: _Optional[float] = ...) -> None: ...

class CommandRequest(_message.Message):
    __slots__ = ("scene_id", "commands", "at_tick", "idempotency_key")
    SCENE_ID_FIELD_NUMBER: _ClassVar[int]
    COMMANDS_FIELD_NUMBER: _ClassVar[int]
    AT_TICK_FIELD_NUMBER: _ClassVar[int]
    IDEMPOTENCY_KEY_FIELD_NUMBER: _ClassVar[int]
    scene_id: str
    commands: _containers.RepeatedCompositeFieldContainer[Command]
    at_tick: int
    idempotency_key: str
    def __init__(self, scene_id: _Optional[str] = ..., commands: _Optional[_Iterable[_Union[Command, _Mapping]]] = ..., at_tick: _Optional[int] = ..., idempotency_key: _Optional[str] = ...) -> None: ...

class RunScenarioRequest(_message.Message):
    __slots__ = ("scene_id", "scenario", "idempotency_key")
    SCENE_ID_FIELD_NUMBER: _ClassVar[int]
    SCENARIO_FIELD_NUMBER: _ClassVar[int]
    IDEMPOTENCY_KEY_FIELD_NUMBER: _ClassVar[int]
    scene_id: str
    scenario: str
    idempotency_key: str
    def __init__(self, scene_id: _Optional[str] = ..., scenario: _Optional[str] = ..., idempotency_key: _Optional[str] = ...) -> None: ...

class UploadAssetRequest(_message.Message):
    __slots__ = ("name", "format", "data", "unit_scale")
    NAME_FIELD_NUMBER: _ClassVar[int]
    FORMAT_FIELD_NUMBER: _ClassVar[int]
    DATA_FIELD_NUMBER: _ClassVar[int]
    UNIT_SCALE_FIELD_NUMBER: _ClassVar[int]
    name: str
    format: str
    data: bytes
    unit_scale: float
    def __init__(self, name: _Optional[str] = ..., format: _Optional[str] = ..., data: _Optional[bytes] = ..., unit_scale: _Optional[float] = ...) -> None: ...

class AssetInfo(_message.Message):
    __slots__ = ("hash", "name", "format", "size_bytes", "clips", "skeleton")
    HASH_FIELD_NUMBER: _ClassVar[int]
    NAME_FIELD_NUMBER: _ClassVar[int]
    FORMAT_FIELD_NUMBER: _ClassVar[int]
    SIZE_BYTES_FIELD_NUMBER: _ClassVar[int]
    CLIPS_FIELD_NUMBER: _ClassVar[int]
    SKELETON_FIELD_NUMBER: _ClassVar[int]
    hash: str
    name: str
    format: str
    size_bytes: int
    clips: _containers.RepeatedScalarFieldContainer[str]
    skeleton: _skeleton_pb2.SkeletonDescription
    def __init__(self, hash: _Optional[str] = ..., name: _Optional[str] = ..., format: _Optional[str] = ..., size_bytes: _Optional[int] = ..., clips: _Optional[_Iterable[str]] = ..., skeleton: _Optional[_Union[_skeleton_pb2.SkeletonDescription, _Mapping]] = ...) -> None: ...

class AssetRef(_message.Message):
    __slots__ = ("hash",)
    HASH_FIELD_NUMBER: _ClassVar[int]
    hash: str
    def __init__(self, hash: _Optional[str] = ...) -> None: ...

class ListAssetsRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class ListAssetsResponse(_message.Message):
    __slots__ = ("assets",)
    ASSETS_FIELD_NUMBER: _ClassVar[int]
    assets: _containers.RepeatedCompositeFieldContainer[AssetInfo]
    def __init__(self, assets: _Optional[_Iterable[_Union[AssetInfo, _Mapping]]] = ...) -> None: ...

class CreateTenantRequest(_message.Message):
    __slots__ = ("name",)
    NAME_FIELD_NUMBER: _ClassVar[int]
    name: str
    def __init__(self, name: _Optional[str] = ...) -> None: ...

class Tenant(_message.Message):
    __slots__ = ("id", "name")
    ID_FIELD_NUMBER: _ClassVar[int]
    NAME_FIELD_NUMBER: _ClassVar[int]
    id: str
    name: str
    def __init__(self, id: _Optional[str] = ..., name: _Optional[str] = ...) -> None: ...

class CreateTokenRequest(_message.Message):
    __slots__ = ("tenant_id", "scopes")
    TENANT_ID_FIELD_NUMBER: _ClassVar[int]
    SCOPES_FIELD_NUMBER: _ClassVar[int]
    tenant_id: str
    scopes: _containers.RepeatedScalarFieldContainer[Scope]
    def __init__(self, tenant_id: _Optional[str] = ..., scopes: _Optional[_Iterable[_Union[Scope, str]]] = ...) -> None: ...

class Token(_message.Message):
    __slots__ = ("id", "tenant_id", "scopes", "secret")
    ID_FIELD_NUMBER: _ClassVar[int]
    TENANT_ID_FIELD_NUMBER: _ClassVar[int]
    SCOPES_FIELD_NUMBER: _ClassVar[int]
    SECRET_FIELD_NUMBER: _ClassVar[int]
    id: str
    tenant_id: str
    scopes: _containers.RepeatedScalarFieldContainer[Scope]
    secret: str
    def __init__(self, id: _Optional[str] = ..., tenant_id: _Optional[str] = ..., scopes: _Optional[_Iterable[_Union[Scope, str]]] = ..., secret: _Optional[str] = ...) -> None: ...

class CreateTicketRequest(_message.Message):
    __slots__ = ("scene_id",)
    SCENE_ID_FIELD_NUMBER: _ClassVar[int]
    scene_id: str
    def __init__(self, scene_id: _Optional[str] = ...) -> None: ...

class Ticket(_message.Message):
    __slots__ = ("ticket", "expires_unix_ns")
    TICKET_FIELD_NUMBER: _ClassVar[int]
    EXPIRES_UNIX_NS_FIELD_NUMBER: _ClassVar[int]
    ticket: str
    expires_unix_ns: int
    def __init__(self, ticket: _Optional[str] = ..., expires_unix_ns: _Optional[int] = ...) -> None: ...
