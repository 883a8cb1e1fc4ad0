from pickbus.v1 import common_pb2 as _common_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class CameraIntrinsics(_message.Message):
    __slots__ = ("width", "height", "fx", "fy", "cx", "cy", "distortion")
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    FX_FIELD_NUMBER: _ClassVar[int]
    FY_FIELD_NUMBER: _ClassVar[int]
    CX_FIELD_NUMBER: _ClassVar[int]
    CY_FIELD_NUMBER: _ClassVar[int]
    DISTORTION_FIELD_NUMBER: _ClassVar[int]
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, width: _Optional[int] = ..., height: _Optional[int] = ..., fx: _Optional[float] = ..., fy: _Optional[float] = ..., cx: _Optional[float] = ..., cy: _Optional[float] = ..., distortion: _Optional[_Iterable[float]] = ...) -> None: ...

class CameraImage(_message.Message):
    __slots__ = ("header", "encoding", "width", "height", "step", "data", "intrinsics", "extrinsics")
    class Encoding(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
        __slots__ = ()
        ENCODING_UNSPECIFIED: _ClassVar[CameraImage.Encoding]
        RGB8: _ClassVar[CameraImage.Encoding]
        JPEG: _ClassVar[CameraImage.Encoding]
        PNG: _ClassVar[CameraImage.Encoding]
    ENCODING_UNSPECIFIED: CameraImage.Encoding
    RGB8: CameraImage.Encoding
    JPEG: CameraImage.Encoding
    PNG: CameraImage.Encoding
    HEADER_FIELD_NUMBER: _ClassVar[int]
    ENCODING_FIELD_NUMBER: _ClassVar[int]
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    STEP_FIELD_NUMBER: _ClassVar[int]
    DATA_FIELD_NUMBER: _ClassVar[int]
    INTRINSICS_FIELD_NUMBER: _ClassVar[int]
    EXTRINSICS_FIELD_NUMBER: _ClassVar[int]
    header: _common_pb2.Header
    encoding: CameraImage.Encoding
    width: int
    height: int
    step: int
    data: bytes
    intrinsics: CameraIntrinsics
    extrinsics: _common_pb2.Transform
    def __init__(self, header: _Optional[_Union[_common_pb2.Header, _Mapping]] = ..., encoding: _Optional[_Union[CameraImage.Encoding, str]] = ..., width: _Optional[int] = ..., height: _Optional[int] = ..., step: _Optional[int] = ..., data: _Optional[bytes] = ..., intrinsics: _Optional[_Union[CameraIntrinsics, _Mapping]] = ..., extrinsics: _Optional[_Union[_common_pb2.Transform, _Mapping]] = ...) -> None: ...
