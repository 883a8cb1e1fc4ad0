from pickbus.v1 import common_pb2 as _common_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class ScoredBlock(_message.Message):
    __slots__ = ("block_id", "altitude_mm", "value", "points")
    BLOCK_ID_FIELD_NUMBER: _ClassVar[int]
    ALTITUDE_MM_FIELD_NUMBER: _ClassVar[int]
    VALUE_FIELD_NUMBER: _ClassVar[int]
    POINTS_FIELD_NUMBER: _ClassVar[int]
    block_id: str
    altitude_mm: float
    value: int
    points: float
    def __init__(self, block_id: _Optional[str] = ..., altitude_mm: _Optional[float] = ..., value: _Optional[int] = ..., points: _Optional[float] = ...) -> None: ...

class TeamScore(_message.Message):
    __slots__ = ("team", "score", "static_stacked", "dynamic_stacked", "blocks", "toppled")
    TEAM_FIELD_NUMBER: _ClassVar[int]
    SCORE_FIELD_NUMBER: _ClassVar[int]
    STATIC_STACKED_FIELD_NUMBER: _ClassVar[int]
    DYNAMIC_STACKED_FIELD_NUMBER: _ClassVar[int]
    BLOCKS_FIELD_NUMBER: _ClassVar[int]
    TOPPLED_FIELD_NUMBER: _ClassVar[int]
    team: str
    score: float
    static_stacked: int
    dynamic_stacked: int
    blocks: _containers.RepeatedCompositeFieldContainer[ScoredBlock]
    toppled: bool
    def __init__(self, team: _Optional[str] = ..., score: _Optional[float] = ..., static_stacked: _Optional[int] = ..., dynamic_stacked: _Optional[int] = ..., blocks: _Optional[_Iterable[_Union[ScoredBlock, _Mapping]]] = ..., toppled: _Optional[bool] = ...) -> None: ...

class MatchScore(_message.Message):
    __slots__ = ("header", "match_time_s", "duration_s", "final", "teams")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    MATCH_TIME_S_FIELD_NUMBER: _ClassVar[int]
    DURATION_S_FIELD_NUMBER: _ClassVar[int]
    FINAL_FIELD_NUMBER: _ClassVar[int]
    TEAMS_FIELD_NUMBER: _ClassVar[int]
    header: _common_pb2.Header
    match_time_s: float
    duration_s: float
    final: bool
    teams: _containers.RepeatedCompositeFieldContainer[TeamScore]
    def __init__(self, header: _Optional[_Union[_common_pb2.Header, _Mapping]] = ..., match_time_s: _Optional[float] = ..., duration_s: _Optional[float] = ..., final: _Optional[bool] = ..., teams: _Optional[_Iterable[_Union[TeamScore, _Mapping]]] = ...) -> None: ...
