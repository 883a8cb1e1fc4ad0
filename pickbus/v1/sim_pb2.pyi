from pickbus.v1 import common_pb2 as _common_pb2
from pickbus.v1 import perception_pb2 as _perception_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class BlockTruth(_message.Message):
    __slots__ = ("block_id", "kind", "team", "pose")
    BLOCK_ID_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    TEAM_FIELD_NUMBER: _ClassVar[int]
    POSE_FIELD_NUMBER: _ClassVar[int]
    block_id: str
    kind: _perception_pb2.BlockKind
    team: str
    pose: _common_pb2.Pose
    def __init__(self, block_id: _Optional[str] = ..., kind: _Optional[_Union[_perception_pb2.BlockKind, str]] = ..., team: _Optional[str] = ..., pose: _Optional[_Union[_common_pb2.Pose, _Mapping]] = ...) -> None: ...

class SimTruth(_message.Message):
    __slots__ = ("header", "blocks", "turntable_angle_rad", "turntable_speed_rad_s", "seed")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    BLOCKS_FIELD_NUMBER: _ClassVar[int]
    TURNTABLE_ANGLE_RAD_FIELD_NUMBER: _ClassVar[int]
    TURNTABLE_SPEED_RAD_S_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    header: _common_pb2.Header
    blocks: _containers.RepeatedCompositeFieldContainer[BlockTruth]
    turntable_angle_rad: float
    turntable_speed_rad_s: float
    seed: int
    def __init__(self, header: _Optional[_Union[_common_pb2.Header, _Mapping]] = ..., blocks: _Optional[_Iterable[_Union[BlockTruth, _Mapping]]] = ..., turntable_angle_rad: _Optional[float] = ..., turntable_speed_rad_s: _Optional[float] = ..., seed: _Optional[int] = ...) -> None: ...
