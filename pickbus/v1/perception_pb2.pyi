from pickbus.v1 import common_pb2 as _common_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class BlockKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    BLOCK_KIND_UNSPECIFIED: _ClassVar[BlockKind]
    STATIC: _ClassVar[BlockKind]
    DYNAMIC: _ClassVar[BlockKind]
BLOCK_KIND_UNSPECIFIED: BlockKind
STATIC: BlockKind
DYNAMIC: BlockKind

class BlockDetection(_message.Message):
    __slots__ = ("block_id", "tag_ids", "pose", "covariance", "confidence", "kind", "up_face", "image_stamp_ns")
    BLOCK_ID_FIELD_NUMBER: _ClassVar[int]
    TAG_IDS_FIELD_NUMBER: _ClassVar[int]
    POSE_FIELD_NUMBER: _ClassVar[int]
    COVARIANCE_FIELD_NUMBER: _ClassVar[int]
    CONFIDENCE_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    UP_FACE_FIELD_NUMBER: _ClassVar[int]
    IMAGE_STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    block_id: str
    tag_ids: _containers.RepeatedScalarFieldContainer[int]
    pose: _common_pb2.Pose
    covariance: _containers.RepeatedScalarFieldContainer[float]
    confidence: float
    kind: BlockKind
    up_face: str
    image_stamp_ns: int
    def __init__(self, block_id: _Optional[str] = ..., tag_ids: _Optional[_Iterable[int]] = ..., pose: _Optional[_Union[_common_pb2.Pose, _Mapping]] = ..., covariance: _Optional[_Iterable[float]] = ..., confidence: _Optional[float] = ..., kind: _Optional[_Union[BlockKind, str]] = ..., up_face: _Optional[str] = ..., image_stamp_ns: _Optional[int] = ...) -> None: ...

class BlockDetections(_message.Message):
    __slots__ = ("header", "detections", "image_seq")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    DETECTIONS_FIELD_NUMBER: _ClassVar[int]
    IMAGE_SEQ_FIELD_NUMBER: _ClassVar[int]
    header: _common_pb2.Header
    detections: _containers.RepeatedCompositeFieldContainer[BlockDetection]
    image_seq: int
    def __init__(self, header: _Optional[_Union[_common_pb2.Header, _Mapping]] = ..., detections: _Optional[_Iterable[_Union[BlockDetection, _Mapping]]] = ..., image_seq: _Optional[int] = ...) -> None: ...

class TurntableTrack(_message.Message):
    __slots__ = ("header", "omega_rad_s", "omega_std_rad_s", "phase_rad", "centre_base", "blocks")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    OMEGA_RAD_S_FIELD_NUMBER: _ClassVar[int]
    OMEGA_STD_RAD_S_FIELD_NUMBER: _ClassVar[int]
    PHASE_RAD_FIELD_NUMBER: _ClassVar[int]
    CENTRE_BASE_FIELD_NUMBER: _ClassVar[int]
    BLOCKS_FIELD_NUMBER: _ClassVar[int]
    header: _common_pb2.Header
    omega_rad_s: float
    omega_std_rad_s: float
    phase_rad: float
    centre_base: _common_pb2.Vector3
    blocks: _containers.RepeatedCompositeFieldContainer[BlockDetection]
    def __init__(self, header: _Optional[_Union[_common_pb2.Header, _Mapping]] = ..., omega_rad_s: _Optional[float] = ..., omega_std_rad_s: _Optional[float] = ..., phase_rad: _Optional[float] = ..., centre_base: _Optional[_Union[_common_pb2.Vector3, _Mapping]] = ..., blocks: _Optional[_Iterable[_Union[BlockDetection, _Mapping]]] = ...) -> None: ...

class PredictRequest(_message.Message):
    __slots__ = ("block_id", "time_ns")
    BLOCK_ID_FIELD_NUMBER: _ClassVar[int]
    TIME_NS_FIELD_NUMBER: _ClassVar[int]
    block_id: str
    time_ns: int
    def __init__(self, block_id: _Optional[str] = ..., time_ns: _Optional[int] = ...) -> None: ...

class PredictResponse(_message.Message):
    __slots__ = ("ok", "message", "block")
    OK_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    BLOCK_FIELD_NUMBER: _ClassVar[int]
    ok: bool
    message: str
    block: BlockDetection
    def __init__(self, ok: _Optional[bool] = ..., message: _Optional[str] = ..., block: _Optional[_Union[BlockDetection, _Mapping]] = ...) -> None: ...
