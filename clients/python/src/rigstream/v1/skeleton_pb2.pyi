from rigstream.v1 import types_pb2 as _types_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class Joint(_message.Message):
    __slots__ = ("name", "parent", "rest", "source_index")
    NAME_FIELD_NUMBER: _ClassVar[int]
    PARENT_FIELD_NUMBER: _ClassVar[int]
    REST_FIELD_NUMBER: _ClassVar[int]
    SOURCE_INDEX_FIELD_NUMBER: _ClassVar[int]
    name: str
    parent: int
    rest: _types_pb2.Transform
    source_index: int
    def __init__(self, name: _Optional[str] = ..., parent: _Optional[int] = ..., rest: _Optional[_Union[_types_pb2.Transform, _Mapping]] = ..., source_index: _Optional[int] = ...) -> None: ...

class Skin(_message.Message):
    __slots__ = ("name", "joints", "inverse_bind_matrices")
    NAME_FIELD_NUMBER: _ClassVar[int]
    JOINTS_FIELD_NUMBER: _ClassVar[int]
    INVERSE_BIND_MATRICES_FIELD_NUMBER: _ClassVar[int]
    name: str
    joints: _containers.RepeatedScalarFieldContainer[int]
    inverse_bind_matrices: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, name: _Optional[str] = ..., joints: _Optional[_Iterable[int]] = ..., inverse_bind_matrices: _Optional[_Iterable[float]] = ...) -> None: ...

class MorphSet(_message.Message):
    __slots__ = ("joint", "target_names", "default_weights")
    JOINT_FIELD_NUMBER: _ClassVar[int]
    TARGET_NAMES_FIELD_NUMBER: _ClassVar[int]
    DEFAULT_WEIGHTS_FIELD_NUMBER: _ClassVar[int]
    joint: int
    target_names: _containers.RepeatedScalarFieldContainer[str]
    default_weights: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, joint: _Optional[int] = ..., target_names: _Optional[_Iterable[str]] = ..., default_weights: _Optional[_Iterable[float]] = ...) -> None: ...

class SkeletonDescription(_message.Message):
    __slots__ = ("asset_hash", "joints", "skins", "morph_sets", "codec_layout", "skeleton_id")
    ASSET_HASH_FIELD_NUMBER: _ClassVar[int]
    JOINTS_FIELD_NUMBER: _ClassVar[int]
    SKINS_FIELD_NUMBER: _ClassVar[int]
    MORPH_SETS_FIELD_NUMBER: _ClassVar[int]
    CODEC_LAYOUT_FIELD_NUMBER: _ClassVar[int]
    SKELETON_ID_FIELD_NUMBER: _ClassVar[int]
    asset_hash: str
    joints: _containers.RepeatedCompositeFieldContainer[Joint]
    skins: _containers.RepeatedCompositeFieldContainer[Skin]
    morph_sets: _containers.RepeatedCompositeFieldContainer[MorphSet]
    codec_layout: bytes
    skeleton_id: int
    def __init__(self, asset_hash: _Optional[str] = ..., joints: _Optional[_Iterable[_Union[Joint, _Mapping]]] = ..., skins: _Optional[_Iterable[_Union[Skin, _Mapping]]] = ..., morph_sets: _Optional[_Iterable[_Union[MorphSet, _Mapping]]] = ..., codec_layout: _Optional[bytes] = ..., skeleton_id: _Optional[int] = ...) -> None: ...
