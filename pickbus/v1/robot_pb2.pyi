from pickbus.v1 import common_pb2 as _common_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class RefusalCode(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    REFUSAL_NONE: _ClassVar[RefusalCode]
    MALFORMED: _ClassVar[RefusalCode]
    WRONG_DOF: _ClassVar[RefusalCode]
    NOT_FINITE: _ClassVar[RefusalCode]
    POSITION_LIMIT: _ClassVar[RefusalCode]
    VELOCITY_LIMIT: _ClassVar[RefusalCode]
    ACCELERATION_LIMIT: _ClassVar[RefusalCode]
    TIME_NOT_INCREASING: _ClassVar[RefusalCode]
    START_TOO_FAR: _ClassVar[RefusalCode]
    GRIPPER_RANGE: _ClassVar[RefusalCode]
    EMPTY: _ClassVar[RefusalCode]
    NOT_READY: _ClassVar[RefusalCode]
    PREEMPTED: _ClassVar[RefusalCode]
REFUSAL_NONE: RefusalCode
MALFORMED: RefusalCode
WRONG_DOF: RefusalCode
NOT_FINITE: RefusalCode
POSITION_LIMIT: RefusalCode
VELOCITY_LIMIT: RefusalCode
ACCELERATION_LIMIT: RefusalCode
TIME_NOT_INCREASING: RefusalCode
START_TOO_FAR: RefusalCode
GRIPPER_RANGE: RefusalCode
EMPTY: RefusalCode
NOT_READY: RefusalCode
PREEMPTED: RefusalCode

class JointState(_message.Message):
    __slots__ = ("header", "name", "position", "velocity", "effort_ext", "position_cmd")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    NAME_FIELD_NUMBER: _ClassVar[int]
    POSITION_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_FIELD_NUMBER: _ClassVar[int]
    EFFORT_EXT_FIELD_NUMBER: _ClassVar[int]
    POSITION_CMD_FIELD_NUMBER: _ClassVar[int]
    header: _common_pb2.Header
    name: _containers.RepeatedScalarFieldContainer[str]
    position: _containers.RepeatedScalarFieldContainer[float]
    velocity: _containers.RepeatedScalarFieldContainer[float]
    effort_ext: _containers.RepeatedScalarFieldContainer[float]
    position_cmd: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, header: _Optional[_Union[_common_pb2.Header, _Mapping]] = ..., name: _Optional[_Iterable[str]] = ..., position: _Optional[_Iterable[float]] = ..., velocity: _Optional[_Iterable[float]] = ..., effort_ext: _Optional[_Iterable[float]] = ..., position_cmd: _Optional[_Iterable[float]] = ...) -> None: ...

class JointTarget(_message.Message):
    __slots__ = ("header", "command_id", "position", "velocity_scale")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    COMMAND_ID_FIELD_NUMBER: _ClassVar[int]
    POSITION_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_SCALE_FIELD_NUMBER: _ClassVar[int]
    header: _common_pb2.Header
    command_id: int
    position: _containers.RepeatedScalarFieldContainer[float]
    velocity_scale: float
    def __init__(self, header: _Optional[_Union[_common_pb2.Header, _Mapping]] = ..., command_id: _Optional[int] = ..., position: _Optional[_Iterable[float]] = ..., velocity_scale: _Optional[float] = ...) -> None: ...

class JointTrajectoryPoint(_message.Message):
    __slots__ = ("position", "velocity", "time_from_start_s")
    POSITION_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_FIELD_NUMBER: _ClassVar[int]
    TIME_FROM_START_S_FIELD_NUMBER: _ClassVar[int]
    position: _containers.RepeatedScalarFieldContainer[float]
    velocity: _containers.RepeatedScalarFieldContainer[float]
    time_from_start_s: float
    def __init__(self, position: _Optional[_Iterable[float]] = ..., velocity: _Optional[_Iterable[float]] = ..., time_from_start_s: _Optional[float] = ...) -> None: ...

class JointTrajectory(_message.Message):
    __slots__ = ("header", "command_id", "points")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    COMMAND_ID_FIELD_NUMBER: _ClassVar[int]
    POINTS_FIELD_NUMBER: _ClassVar[int]
    header: _common_pb2.Header
    command_id: int
    points: _containers.RepeatedCompositeFieldContainer[JointTrajectoryPoint]
    def __init__(self, header: _Optional[_Union[_common_pb2.Header, _Mapping]] = ..., command_id: _Optional[int] = ..., points: _Optional[_Iterable[_Union[JointTrajectoryPoint, _Mapping]]] = ...) -> None: ...

class StopCommand(_message.Message):
    __slots__ = ("header", "command_id")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    COMMAND_ID_FIELD_NUMBER: _ClassVar[int]
    header: _common_pb2.Header
    command_id: int
    def __init__(self, header: _Optional[_Union[_common_pb2.Header, _Mapping]] = ..., command_id: _Optional[int] = ...) -> None: ...

class GripperCommand(_message.Message):
    __slots__ = ("header", "command_id", "mode", "width", "speed", "force", "epsilon_inner", "epsilon_outer")
    class Mode(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
        __slots__ = ()
        MODE_UNSPECIFIED: _ClassVar[GripperCommand.Mode]
        MOVE: _ClassVar[GripperCommand.Mode]
        GRASP: _ClassVar[GripperCommand.Mode]
        STOP: _ClassVar[GripperCommand.Mode]
        HOMING: _ClassVar[GripperCommand.Mode]
    MODE_UNSPECIFIED: GripperCommand.Mode
    MOVE: GripperCommand.Mode
    GRASP: GripperCommand.Mode
    STOP: GripperCommand.Mode
    HOMING: GripperCommand.Mode
    HEADER_FIELD_NUMBER: _ClassVar[int]
    COMMAND_ID_FIELD_NUMBER: _ClassVar[int]
    MODE_FIELD_NUMBER: _ClassVar[int]
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    SPEED_FIELD_NUMBER: _ClassVar[int]
    FORCE_FIELD_NUMBER: _ClassVar[int]
    EPSILON_INNER_FIELD_NUMBER: _ClassVar[int]
    EPSILON_OUTER_FIELD_NUMBER: _ClassVar[int]
    header: _common_pb2.Header
    command_id: int
    mode: GripperCommand.Mode
    width: float
    speed: float
    force: float
    epsilon_inner: float
    epsilon_outer: float
    def __init__(self, header: _Optional[_Union[_common_pb2.Header, _Mapping]] = ..., command_id: _Optional[int] = ..., mode: _Optional[_Union[GripperCommand.Mode, str]] = ..., width: _Optional[float] = ..., speed: _Optional[float] = ..., force: _Optional[float] = ..., epsilon_inner: _Optional[float] = ..., epsilon_outer: _Optional[float] = ...) -> None: ...

class GripperState(_message.Message):
    __slots__ = ("header", "width", "max_width", "speed", "force", "is_grasped", "is_moving", "command_id")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    MAX_WIDTH_FIELD_NUMBER: _ClassVar[int]
    SPEED_FIELD_NUMBER: _ClassVar[int]
    FORCE_FIELD_NUMBER: _ClassVar[int]
    IS_GRASPED_FIELD_NUMBER: _ClassVar[int]
    IS_MOVING_FIELD_NUMBER: _ClassVar[int]
    COMMAND_ID_FIELD_NUMBER: _ClassVar[int]
    header: _common_pb2.Header
    width: float
    max_width: float
    speed: float
    force: float
    is_grasped: bool
    is_moving: bool
    command_id: int
    def __init__(self, header: _Optional[_Union[_common_pb2.Header, _Mapping]] = ..., width: _Optional[float] = ..., max_width: _Optional[float] = ..., speed: _Optional[float] = ..., force: _Optional[float] = ..., is_grasped: _Optional[bool] = ..., is_moving: _Optional[bool] = ..., command_id: _Optional[int] = ...) -> None: ...

class CommandResult(_message.Message):
    __slots__ = ("header", "command_id", "accepted", "code", "message", "command_type")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    COMMAND_ID_FIELD_NUMBER: _ClassVar[int]
    ACCEPTED_FIELD_NUMBER: _ClassVar[int]
    CODE_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    COMMAND_TYPE_FIELD_NUMBER: _ClassVar[int]
    header: _common_pb2.Header
    command_id: int
    accepted: bool
    code: RefusalCode
    message: str
    command_type: str
    def __init__(self, header: _Optional[_Union[_common_pb2.Header, _Mapping]] = ..., command_id: _Optional[int] = ..., accepted: _Optional[bool] = ..., code: _Optional[_Union[RefusalCode, str]] = ..., message: _Optional[str] = ..., command_type: _Optional[str] = ...) -> None: ...

class MotionState(_message.Message):
    __slots__ = ("header", "command_id", "phase", "progress", "time_remaining_s", "max_joint_error")
    class Phase(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
        __slots__ = ()
        PHASE_UNSPECIFIED: _ClassVar[MotionState.Phase]
        IDLE: _ClassVar[MotionState.Phase]
        MOVING: _ClassVar[MotionState.Phase]
        ARRIVED: _ClassVar[MotionState.Phase]
        STOPPING: _ClassVar[MotionState.Phase]
        STOPPED: _ClassVar[MotionState.Phase]
    PHASE_UNSPECIFIED: MotionState.Phase
    IDLE: MotionState.Phase
    MOVING: MotionState.Phase
    ARRIVED: MotionState.Phase
    STOPPING: MotionState.Phase
    STOPPED: MotionState.Phase
    HEADER_FIELD_NUMBER: _ClassVar[int]
    COMMAND_ID_FIELD_NUMBER: _ClassVar[int]
    PHASE_FIELD_NUMBER: _ClassVar[int]
    PROGRESS_FIELD_NUMBER: _ClassVar[int]
    TIME_REMAINING_S_FIELD_NUMBER: _ClassVar[int]
    MAX_JOINT_ERROR_FIELD_NUMBER: _ClassVar[int]
    header: _common_pb2.Header
    command_id: int
    phase: MotionState.Phase
    progress: float
    time_remaining_s: float
    max_joint_error: float
    def __init__(self, header: _Optional[_Union[_common_pb2.Header, _Mapping]] = ..., command_id: _Optional[int] = ..., phase: _Optional[_Union[MotionState.Phase, str]] = ..., progress: _Optional[float] = ..., time_remaining_s: _Optional[float] = ..., max_joint_error: _Optional[float] = ...) -> None: ...
