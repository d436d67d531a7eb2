from rigstream.v1 import types_pb2 as _types_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class ImageFormat(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    IMAGE_FORMAT_UNSPECIFIED: _ClassVar[ImageFormat]
    IMAGE_FORMAT_PNG: _ClassVar[ImageFormat]
    IMAGE_FORMAT_RGBA8: _ClassVar[ImageFormat]
    IMAGE_FORMAT_JPEG: _ClassVar[ImageFormat]

class Shading(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    SHADING_UNSPECIFIED: _ClassVar[Shading]
    SHADING_LIT: _ClassVar[Shading]
    SHADING_TOON: _ClassVar[Shading]
    SHADING_FLAT: _ClassVar[Shading]

class Skinning(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    SKINNING_UNSPECIFIED: _ClassVar[Skinning]
    SKINNING_LINEAR: _ClassVar[Skinning]
    SKINNING_DUAL_QUATERNION: _ClassVar[Skinning]
IMAGE_FORMAT_UNSPECIFIED: ImageFormat
IMAGE_FORMAT_PNG: ImageFormat
IMAGE_FORMAT_RGBA8: ImageFormat
IMAGE_FORMAT_JPEG: ImageFormat
SHADING_UNSPECIFIED: Shading
SHADING_LIT: Shading
SHADING_TOON: Shading
SHADING_FLAT: Shading
SKINNING_UNSPECIFIED: Skinning
SKINNING_LINEAR: Skinning
SKINNING_DUAL_QUATERNION: Skinning

class Camera(_message.Message):
    __slots__ = ("position", "target", "fov_y_deg")
    POSITION_FIELD_NUMBER: _ClassVar[int]
    TARGET_FIELD_NUMBER: _ClassVar[int]
    FOV_Y_DEG_FIELD_NUMBER: _ClassVar[int]
    position: _types_pb2.Vec3
    target: _types_pb2.Vec3
    fov_y_deg: float
    def __init__(self, position: _Optional[_Union[_types_pb2.Vec3, _Mapping]] = ..., target: _Optional[_Union[_types_pb2.Vec3, _Mapping]] = ..., fov_y_deg: _Optional[float] = ...) -> None: ...

class RenderRequest(_message.Message):
    __slots__ = ("scene_id", "tick", "camera", "width", "height", "format", "shading", "skinning", "character_ids", "quality", "no_outline", "no_msaa")
    SCENE_ID_FIELD_NUMBER: _ClassVar[int]
    TICK_FIELD_NUMBER: _ClassVar[int]
    CAMERA_FIELD_NUMBER: _ClassVar[int]
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    FORMAT_FIELD_NUMBER: _ClassVar[int]
    SHADING_FIELD_NUMBER: _ClassVar[int]
    SKINNING_FIELD_NUMBER: _ClassVar[int]
    CHARACTER_IDS_FIELD_NUMBER: _ClassVar[int]
    QUALITY_FIELD_NUMBER: _ClassVar[int]
    NO_OUTLINE_FIELD_NUMBER: _ClassVar[int]
    NO_MSAA_FIELD_NUMBER: _ClassVar[int]
    scene_id: str
    tick: int
    camera: Camera
    width: int
    height: int
    format: ImageFormat
    shading: Shading
    skinning: Skinning
    character_ids: _containers.RepeatedScalarFieldContainer[int]
    quality: int
    no_outline: bool
    no_msaa: bool
    def __init__(self, scene_id: _Optional[str] = ..., tick: _Optional[int] = ..., camera: _Optional[_Union[Camera, _Mapping]] = ..., width: _Optional[int] = ..., height: _Optional[int] = ..., format: _Optional[_Union[ImageFormat, str]] = ..., shading: _Optional[_Union[Shading, str]] = ..., skinning: _Optional[_Union[Skinning, str]] = ..., character_ids: _Optional[_Iterable[int]] = ..., quality: _Optional[int] = ..., no_outline: _Optional[bool] = ..., no_msaa: _Optional[bool] = ...) -> None: ...

class RenderResponse(_message.Message):
    __slots__ = ("tick", "width", "height", "format", "image", "adapter", "skipped")
    TICK_FIELD_NUMBER: _ClassVar[int]
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    FORMAT_FIELD_NUMBER: _ClassVar[int]
    IMAGE_FIELD_NUMBER: _ClassVar[int]
    ADAPTER_FIELD_NUMBER: _ClassVar[int]
    SKIPPED_FIELD_NUMBER: _ClassVar[int]
    tick: int
    width: int
    height: int
    format: ImageFormat
    image: bytes
    adapter: str
    skipped: int
    def __init__(self, tick: _Optional[int] = ..., width: _Optional[int] = ..., height: _Optional[int] = ..., format: _Optional[_Union[ImageFormat, str]] = ..., image: _Optional[bytes] = ..., adapter: _Optional[str] = ..., skipped: _Optional[int] = ...) -> None: ...
