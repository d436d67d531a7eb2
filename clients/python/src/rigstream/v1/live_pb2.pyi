from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class LiveFilter(_message.Message):
    __slots__ = ("butterworth", "one_euro")
    BUTTERWORTH_FIELD_NUMBER: _ClassVar[int]
    ONE_EURO_FIELD_NUMBER: _ClassVar[int]
    butterworth: LiveButterworth
    one_euro: LiveOneEuro
    def __init__(self, butterworth: _Optional[_Union[LiveButterworth, _Mapping]] = ..., one_euro: _Optional[_Union[LiveOneEuro, _Mapping]] = ...) -> None: ...

class LiveButterworth(_message.Message):
    __slots__ = ("cutoff_hz", "order")
    CUTOFF_HZ_FIELD_NUMBER: _ClassVar[int]
    ORDER_FIELD_NUMBER: _ClassVar[int]
    cutoff_hz: float
    order: int
    def __init__(self, cutoff_hz: _Optional[float] = ..., order: _Optional[int] = ...) -> None: ...

class LiveOneEuro(_message.Message):
    __slots__ = ("min_cutoff_hz", "beta")
    MIN_CUTOFF_HZ_FIELD_NUMBER: _ClassVar[int]
    BETA_FIELD_NUMBER: _ClassVar[int]
    min_cutoff_hz: float
    beta: float
    def __init__(self, min_cutoff_hz: _Optional[float] = ..., beta: _Optional[float] = ...) -> None: ...

class LiveStart(_message.Message):
    __slots__ = ("rate_hz", "filter", "root_joint")
    RATE_HZ_FIELD_NUMBER: _ClassVar[int]
    FILTER_FIELD_NUMBER: _ClassVar[int]
    ROOT_JOINT_FIELD_NUMBER: _ClassVar[int]
    rate_hz: float
    filter: LiveFilter
    root_joint: str
    def __init__(self, rate_hz: _Optional[float] = ..., filter: _Optional[_Union[LiveFilter, _Mapping]] = ..., root_joint: _Optional[str] = ...) -> None: ...

class LiveSample(_message.Message):
    __slots__ = ("sequence", "rotations", "root_translation", "sent_unix_ns")
    SEQUENCE_FIELD_NUMBER: _ClassVar[int]
    ROTATIONS_FIELD_NUMBER: _ClassVar[int]
    ROOT_TRANSLATION_FIELD_NUMBER: _ClassVar[int]
    SENT_UNIX_NS_FIELD_NUMBER: _ClassVar[int]
    sequence: int
    rotations: _containers.RepeatedScalarFieldContainer[float]
    root_translation: _containers.RepeatedScalarFieldContainer[float]
    sent_unix_ns: int
    def __init__(self, sequence: _Optional[int] = ..., rotations: _Optional[_Iterable[float]] = ..., root_translation: _Optional[_Iterable[float]] = ..., sent_unix_ns: _Optional[int] = ...) -> None: ...

class PushPosesRequest(_message.Message):
    __slots__ = ("scene_id", "character_id", "start", "samples", "end")
    SCENE_ID_FIELD_NUMBER: _ClassVar[int]
    CHARACTER_ID_FIELD_NUMBER: _ClassVar[int]
    START_FIELD_NUMBER: _ClassVar[int]
    SAMPLES_FIELD_NUMBER: _ClassVar[int]
    END_FIELD_NUMBER: _ClassVar[int]
    scene_id: str
    character_id: int
    start: LiveStart
    samples: _containers.RepeatedCompositeFieldContainer[LiveSample]
    end: bool
    def __init__(self, scene_id: _Optional[str] = ..., character_id: _Optional[int] = ..., start: _Optional[_Union[LiveStart, _Mapping]] = ..., samples: _Optional[_Iterable[_Union[LiveSample, _Mapping]]] = ..., end: _Optional[bool] = ...) -> None: ...

class PushPosesResponse(_message.Message):
    __slots__ = ("samples", "last_sequence", "last_tick", "journal_seq")
    SAMPLES_FIELD_NUMBER: _ClassVar[int]
    LAST_SEQUENCE_FIELD_NUMBER: _ClassVar[int]
    LAST_TICK_FIELD_NUMBER: _ClassVar[int]
    JOURNAL_SEQ_FIELD_NUMBER: _ClassVar[int]
    samples: int
    last_sequence: int
    last_tick: int
    journal_seq: int
    def __init__(self, samples: _Optional[int] = ..., last_sequence: _Optional[int] = ..., last_tick: _Optional[int] = ..., journal_seq: _Optional[int] = ...) -> None: ...
