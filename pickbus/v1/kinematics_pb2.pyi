from pickbus.v1 import common_pb2 as _common_pb2
from pickbus.v1 import robot_pb2 as _robot_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class KinCode(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    KIN_OK: _ClassVar[KinCode]
    KIN_MALFORMED_REQUEST: _ClassVar[KinCode]
    KIN_NOT_FINITE: _ClassVar[KinCode]
    KIN_NON_ORTHONORMAL: _ClassVar[KinCode]
    KIN_JOINT_LIMITS: _ClassVar[KinCode]
    KIN_UNREACHABLE: _ClassVar[KinCode]
    KIN_NO_CONVERGENCE: _ClassVar[KinCode]
    KIN_UNSAFE: _ClassVar[KinCode]
    KIN_UNKNOWN_SOLVER: _ClassVar[KinCode]
    KIN_INTERNAL: _ClassVar[KinCode]
KIN_OK: KinCode
KIN_MALFORMED_REQUEST: KinCode
KIN_NOT_FINITE: KinCode
KIN_NON_ORTHONORMAL: KinCode
KIN_JOINT_LIMITS: KinCode
KIN_UNREACHABLE: KinCode
KIN_NO_CONVERGENCE: KinCode
KIN_UNSAFE: KinCode
KIN_UNKNOWN_SOLVER: KinCode
KIN_INTERNAL: KinCode

class FKRequest(_message.Message):
    __slots__ = ("q",)
    Q_FIELD_NUMBER: _ClassVar[int]
    q: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, q: _Optional[_Iterable[float]] = ...) -> None: ...

class FKResponse(_message.Message):
    __slots__ = ("code", "message", "frames", "tcp")
    CODE_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    FRAMES_FIELD_NUMBER: _ClassVar[int]
    TCP_FIELD_NUMBER: _ClassVar[int]
    code: KinCode
    message: str
    frames: _containers.RepeatedCompositeFieldContainer[_common_pb2.Transform]
    tcp: _common_pb2.Pose
    def __init__(self, code: _Optional[_Union[KinCode, str]] = ..., message: _Optional[str] = ..., frames: _Optional[_Iterable[_Union[_common_pb2.Transform, _Mapping]]] = ..., tcp: _Optional[_Union[_common_pb2.Pose, _Mapping]] = ...) -> None: ...

class JacobianRequest(_message.Message):
    __slots__ = ("q",)
    Q_FIELD_NUMBER: _ClassVar[int]
    q: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, q: _Optional[_Iterable[float]] = ...) -> None: ...

class JacobianResponse(_message.Message):
    __slots__ = ("code", "message", "jacobian")
    CODE_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    JACOBIAN_FIELD_NUMBER: _ClassVar[int]
    code: KinCode
    message: str
    jacobian: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, code: _Optional[_Union[KinCode, str]] = ..., message: _Optional[str] = ..., jacobian: _Optional[_Iterable[float]] = ...) -> None: ...

class IKRequest(_message.Message):
    __slots__ = ("target", "seed", "solver", "timeout_s", "rotation_matrix")
    TARGET_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    SOLVER_FIELD_NUMBER: _ClassVar[int]
    TIMEOUT_S_FIELD_NUMBER: _ClassVar[int]
    ROTATION_MATRIX_FIELD_NUMBER: _ClassVar[int]
    target: _common_pb2.Pose
    seed: _containers.RepeatedScalarFieldContainer[float]
    solver: str
    timeout_s: float
    rotation_matrix: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, target: _Optional[_Union[_common_pb2.Pose, _Mapping]] = ..., seed: _Optional[_Iterable[float]] = ..., solver: _Optional[str] = ..., timeout_s: _Optional[float] = ..., rotation_matrix: _Optional[_Iterable[float]] = ...) -> None: ...

class IKResponse(_message.Message):
    __slots__ = ("code", "message", "q", "pos_err_m", "rot_err_rad", "iterations", "solve_time_s", "solver")
    CODE_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    Q_FIELD_NUMBER: _ClassVar[int]
    POS_ERR_M_FIELD_NUMBER: _ClassVar[int]
    ROT_ERR_RAD_FIELD_NUMBER: _ClassVar[int]
    ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    SOLVE_TIME_S_FIELD_NUMBER: _ClassVar[int]
    SOLVER_FIELD_NUMBER: _ClassVar[int]
    code: KinCode
    message: str
    q: _containers.RepeatedScalarFieldContainer[float]
    pos_err_m: float
    rot_err_rad: float
    iterations: int
    solve_time_s: float
    solver: str
    def __init__(self, code: _Optional[_Union[KinCode, str]] = ..., message: _Optional[str] = ..., q: _Optional[_Iterable[float]] = ..., pos_err_m: _Optional[float] = ..., rot_err_rad: _Optional[float] = ..., iterations: _Optional[int] = ..., solve_time_s: _Optional[float] = ..., solver: _Optional[str] = ...) -> None: ...

class PlanRequest(_message.Message):
    __slots__ = ("start", "waypoints", "joint_goal", "pose_goal", "cartesian_line", "velocity_scale", "acceleration_scale", "dt", "allow_table_contact")
    START_FIELD_NUMBER: _ClassVar[int]
    WAYPOINTS_FIELD_NUMBER: _ClassVar[int]
    JOINT_GOAL_FIELD_NUMBER: _ClassVar[int]
    POSE_GOAL_FIELD_NUMBER: _ClassVar[int]
    CARTESIAN_LINE_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_SCALE_FIELD_NUMBER: _ClassVar[int]
    ACCELERATION_SCALE_FIELD_NUMBER: _ClassVar[int]
    DT_FIELD_NUMBER: _ClassVar[int]
    ALLOW_TABLE_CONTACT_FIELD_NUMBER: _ClassVar[int]
    start: _containers.RepeatedScalarFieldContainer[float]
    waypoints: _containers.RepeatedCompositeFieldContainer[_robot_pb2.JointTrajectoryPoint]
    joint_goal: _robot_pb2.JointTrajectoryPoint
    pose_goal: _common_pb2.Pose
    cartesian_line: bool
    velocity_scale: float
    acceleration_scale: float
    dt: float
    allow_table_contact: bool
    def __init__(self, start: _Optional[_Iterable[float]] = ..., waypoints: _Optional[_Iterable[_Union[_robot_pb2.JointTrajectoryPoint, _Mapping]]] = ..., joint_goal: _Optional[_Union[_robot_pb2.JointTrajectoryPoint, _Mapping]] = ..., pose_goal: _Optional[_Union[_common_pb2.Pose, _Mapping]] = ..., cartesian_line: _Optional[bool] = ..., velocity_scale: _Optional[float] = ..., acceleration_scale: _Optional[float] = ..., dt: _Optional[float] = ..., allow_table_contact: _Optional[bool] = ...) -> None: ...

class PlanResponse(_message.Message):
    __slots__ = ("code", "message", "trajectory", "duration_s")
    CODE_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    TRAJECTORY_FIELD_NUMBER: _ClassVar[int]
    DURATION_S_FIELD_NUMBER: _ClassVar[int]
    code: KinCode
    message: str
    trajectory: _robot_pb2.JointTrajectory
    duration_s: float
    def __init__(self, code: _Optional[_Union[KinCode, str]] = ..., message: _Optional[str] = ..., trajectory: _Optional[_Union[_robot_pb2.JointTrajectory, _Mapping]] = ..., duration_s: _Optional[float] = ...) -> None: ...
