from rigstream.v1 import skeleton_pb2 as _skeleton_pb2
from rigstream.v1 import types_pb2 as _types_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class EventKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    EVENT_KIND_UNSPECIFIED: _ClassVar[EventKind]
    EVENT_KIND_CLIP_STARTED: _ClassVar[EventKind]
    EVENT_KIND_CLIP_ENDED: _ClassVar[EventKind]
    EVENT_KIND_CLIP_LOOPED: _ClassVar[EventKind]
    EVENT_KIND_MARKER: _ClassVar[EventKind]
    EVENT_KIND_FADE_FINISHED: _ClassVar[EventKind]
    EVENT_KIND_BLEND_TRANSITION: _ClassVar[EventKind]
    EVENT_KIND_IMPACT: _ClassVar[EventKind]
    EVENT_KIND_BLENDED_BACK: _ClassVar[EventKind]
EVENT_KIND_UNSPECIFIED: EventKind
EVENT_KIND_CLIP_STARTED: EventKind
EVENT_KIND_CLIP_ENDED: EventKind
EVENT_KIND_CLIP_LOOPED: EventKind
EVENT_KIND_MARKER: EventKind
EVENT_KIND_FADE_FINISHED: EventKind
EVENT_KIND_BLEND_TRANSITION: EventKind
EVENT_KIND_IMPACT: EventKind
EVENT_KIND_BLENDED_BACK: EventKind

class Sphere(_message.Message):
    __slots__ = ("center", "radius")
    CENTER_FIELD_NUMBER: _ClassVar[int]
    RADIUS_FIELD_NUMBER: _ClassVar[int]
    center: _types_pb2.Vec3
    radius: float
    def __init__(self, center: _Optional[_Union[_types_pb2.Vec3, _Mapping]] = ..., radius: _Optional[float] = ...) -> None: ...

class SubscribeRequest(_message.Message):
    __slots__ = ("scene_id", "character_ids", "interest", "rate_divisor", "profile", "joints", "events", "view")
    SCENE_ID_FIELD_NUMBER: _ClassVar[int]
    CHARACTER_IDS_FIELD_NUMBER: _ClassVar[int]
    INTEREST_FIELD_NUMBER: _ClassVar[int]
    RATE_DIVISOR_FIELD_NUMBER: _ClassVar[int]
    PROFILE_FIELD_NUMBER: _ClassVar[int]
    JOINTS_FIELD_NUMBER: _ClassVar[int]
    EVENTS_FIELD_NUMBER: _ClassVar[int]
    VIEW_FIELD_NUMBER: _ClassVar[int]
    scene_id: str
    character_ids: _containers.RepeatedScalarFieldContainer[int]
    interest: Sphere
    rate_divisor: int
    profile: _types_pb2.Profile
    joints: _containers.RepeatedScalarFieldContainer[str]
    events: bool
    view: View
    def __init__(self, scene_id: _Optional[str] = ..., character_ids: _Optional[_Iterable[int]] = ..., interest: _Optional[_Union[Sphere, _Mapping]] = ..., rate_divisor: _Optional[int] = ..., profile: _Optional[_Union[_types_pb2.Profile, str]] = ..., joints: _Optional[_Iterable[str]] = ..., events: _Optional[bool] = ..., view: _Optional[_Union[View, _Mapping]] = ...) -> None: ...

class ViewCamera(_message.Message):
    __slots__ = ("position", "orientation", "vfov_rad", "viewport_height_px", "viewport_width_px")
    POSITION_FIELD_NUMBER: _ClassVar[int]
    ORIENTATION_FIELD_NUMBER: _ClassVar[int]
    VFOV_RAD_FIELD_NUMBER: _ClassVar[int]
    VIEWPORT_HEIGHT_PX_FIELD_NUMBER: _ClassVar[int]
    VIEWPORT_WIDTH_PX_FIELD_NUMBER: _ClassVar[int]
    position: _types_pb2.Vec3
    orientation: _types_pb2.Quat
    vfov_rad: float
    viewport_height_px: int
    viewport_width_px: int
    def __init__(self, position: _Optional[_Union[_types_pb2.Vec3, _Mapping]] = ..., orientation: _Optional[_Union[_types_pb2.Quat, _Mapping]] = ..., vfov_rad: _Optional[float] = ..., viewport_height_px: _Optional[int] = ..., viewport_width_px: _Optional[int] = ...) -> None: ...

class View(_message.Message):
    __slots__ = ("camera", "budget_bytes_per_s")
    CAMERA_FIELD_NUMBER: _ClassVar[int]
    BUDGET_BYTES_PER_S_FIELD_NUMBER: _ClassVar[int]
    camera: ViewCamera
    budget_bytes_per_s: int
    def __init__(self, camera: _Optional[_Union[ViewCamera, _Mapping]] = ..., budget_bytes_per_s: _Optional[int] = ...) -> None: ...

class ViewRejected(_message.Message):
    __slots__ = ("field", "reason", "retry_after_ms")
    FIELD_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    RETRY_AFTER_MS_FIELD_NUMBER: _ClassVar[int]
    field: str
    reason: str
    retry_after_ms: int
    def __init__(self, field: _Optional[str] = ..., reason: _Optional[str] = ..., retry_after_ms: _Optional[int] = ...) -> None: ...

class Event(_message.Message):
    __slots__ = ("tick", "sub_tick", "character_id", "layer", "kind", "clip", "marker")
    TICK_FIELD_NUMBER: _ClassVar[int]
    SUB_TICK_FIELD_NUMBER: _ClassVar[int]
    CHARACTER_ID_FIELD_NUMBER: _ClassVar[int]
    LAYER_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    CLIP_FIELD_NUMBER: _ClassVar[int]
    MARKER_FIELD_NUMBER: _ClassVar[int]
    tick: int
    sub_tick: float
    character_id: int
    layer: int
    kind: EventKind
    clip: str
    marker: str
    def __init__(self, tick: _Optional[int] = ..., sub_tick: _Optional[float] = ..., character_id: _Optional[int] = ..., layer: _Optional[int] = ..., kind: _Optional[_Union[EventKind, str]] = ..., clip: _Optional[str] = ..., marker: _Optional[str] = ...) -> None: ...

class CharacterFrame(_message.Message):
    __slots__ = ("character_id", "payload")
    CHARACTER_ID_FIELD_NUMBER: _ClassVar[int]
    PAYLOAD_FIELD_NUMBER: _ClassVar[int]
    character_id: int
    payload: bytes
    def __init__(self, character_id: _Optional[int] = ..., payload: _Optional[bytes] = ...) -> None: ...

class CharacterAdded(_message.Message):
    __slots__ = ("character_id", "skeleton", "coded_joints")
    CHARACTER_ID_FIELD_NUMBER: _ClassVar[int]
    SKELETON_FIELD_NUMBER: _ClassVar[int]
    CODED_JOINTS_FIELD_NUMBER: _ClassVar[int]
    character_id: int
    skeleton: _skeleton_pb2.SkeletonDescription
    coded_joints: _containers.RepeatedScalarFieldContainer[int]
    def __init__(self, character_id: _Optional[int] = ..., skeleton: _Optional[_Union[_skeleton_pb2.SkeletonDescription, _Mapping]] = ..., coded_joints: _Optional[_Iterable[int]] = ...) -> None: ...

class Frame(_message.Message):
    __slots__ = ("scene_id", "tick", "sim_time_s", "server_time_unix_ns", "characters", "events", "removed_characters", "skipped_ticks", "live")
    SCENE_ID_FIELD_NUMBER: _ClassVar[int]
    TICK_FIELD_NUMBER: _ClassVar[int]
    SIM_TIME_S_FIELD_NUMBER: _ClassVar[int]
    SERVER_TIME_UNIX_NS_FIELD_NUMBER: _ClassVar[int]
    CHARACTERS_FIELD_NUMBER: _ClassVar[int]
    EVENTS_FIELD_NUMBER: _ClassVar[int]
    REMOVED_CHARACTERS_FIELD_NUMBER: _ClassVar[int]
    SKIPPED_TICKS_FIELD_NUMBER: _ClassVar[int]
    LIVE_FIELD_NUMBER: _ClassVar[int]
    scene_id: str
    tick: int
    sim_time_s: float
    server_time_unix_ns: int
    characters: _containers.RepeatedCompositeFieldContainer[CharacterFrame]
    events: _containers.RepeatedCompositeFieldContainer[Event]
    removed_characters: _containers.RepeatedScalarFieldContainer[int]
    skipped_ticks: int
    live: _containers.RepeatedCompositeFieldContainer[LiveMark]
    def __init__(self, scene_id: _Optional[str] = ..., tick: _Optional[int] = ..., sim_time_s: _Optional[float] = ..., server_time_unix_ns: _Optional[int] = ..., characters: _Optional[_Iterable[_Union[CharacterFrame, _Mapping]]] = ..., events: _Optional[_Iterable[_Union[Event, _Mapping]]] = ..., removed_characters: _Optional[_Iterable[int]] = ..., skipped_ticks: _Optional[int] = ..., live: _Optional[_Iterable[_Union[LiveMark, _Mapping]]] = ...) -> None: ...

class LiveMark(_message.Message):
    __slots__ = ("character_id", "sequence", "sent_unix_ns")
    CHARACTER_ID_FIELD_NUMBER: _ClassVar[int]
    SEQUENCE_FIELD_NUMBER: _ClassVar[int]
    SENT_UNIX_NS_FIELD_NUMBER: _ClassVar[int]
    character_id: int
    sequence: int
    sent_unix_ns: int
    def __init__(self, character_id: _Optional[int] = ..., sequence: _Optional[int] = ..., sent_unix_ns: _Optional[int] = ...) -> None: ...

class SubscribeAck(_message.Message):
    __slots__ = ("scene_id", "tick_rate_hz", "rate_divisor", "profile")
    SCENE_ID_FIELD_NUMBER: _ClassVar[int]
    TICK_RATE_HZ_FIELD_NUMBER: _ClassVar[int]
    RATE_DIVISOR_FIELD_NUMBER: _ClassVar[int]
    PROFILE_FIELD_NUMBER: _ClassVar[int]
    scene_id: str
    tick_rate_hz: int
    rate_divisor: int
    profile: _types_pb2.Profile
    def __init__(self, scene_id: _Optional[str] = ..., tick_rate_hz: _Optional[int] = ..., rate_divisor: _Optional[int] = ..., profile: _Optional[_Union[_types_pb2.Profile, str]] = ...) -> None: ...

class Close(_message.Message):
    __slots__ = ("code", "reason")
    CODE_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    code: int
    reason: str
    def __init__(self, code: _Optional[int] = ..., reason: _Optional[str] = ...) -> None: ...

class ServerMessage(_message.Message):
    __slots__ = ("ack", "character_added", "frame", "close", "view_rejected")
    ACK_FIELD_NUMBER: _ClassVar[int]
    CHARACTER_ADDED_FIELD_NUMBER: _ClassVar[int]
    FRAME_FIELD_NUMBER: _ClassVar[int]
    CLOSE_FIELD_NUMBER: _ClassVar[int]
    VIEW_REJECTED_FIELD_NUMBER: _ClassVar[int]
    ack: SubscribeAck
    character_added: CharacterAdded
    frame: Frame
    close: Close
    view_rejected: ViewRejected
    def __init__(self, ack: _Optional[_Union[SubscribeAck, _Mapping]] = ..., character_added: _Optional[_Union[CharacterAdded, _Mapping]] = ..., frame: _Optional[_Union[Frame, _Mapping]] = ..., close: _Optional[_Union[Close, _Mapping]] = ..., view_rejected: _Optional[_Union[ViewRejected, _Mapping]] = ...) -> None: ...

class ClientMessage(_message.Message):
    __slots__ = ("subscribe", "resync", "view")
    SUBSCRIBE_FIELD_NUMBER: _ClassVar[int]
    RESYNC_FIELD_NUMBER: _ClassVar[int]
    VIEW_FIELD_NUMBER: _ClassVar[int]
    subscribe: SubscribeRequest
    resync: Resync
    view: View
    def __init__(self, subscribe: _Optional[_Union[SubscribeRequest, _Mapping]] = ..., resync: _Optional[_Union[Resync, _Mapping]] = ..., view: _Optional[_Union[View, _Mapping]] = ...) -> None: ...

class WatchRequest(_message.Message):
    __slots__ = ("subscribe", "view", "resync")
    SUBSCRIBE_FIELD_NUMBER: _ClassVar[int]
    VIEW_FIELD_NUMBER: _ClassVar[int]
    RESYNC_FIELD_NUMBER: _ClassVar[int]
    subscribe: SubscribeRequest
    view: View
    resync: Resync
    def __init__(self, subscribe: _Optional[_Union[SubscribeRequest, _Mapping]] = ..., view: _Optional[_Union[View, _Mapping]] = ..., resync: _Optional[_Union[Resync, _Mapping]] = ...) -> None: ...

class Resync(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...
