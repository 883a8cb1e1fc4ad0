"""The kinematics service (package ``services.kinematics``): bus adapters only.

:mod:`.service` answers FK, Jacobian, IK and plan queries; :mod:`.plan_service` turns a
PlanRequest into a call of the planners. The maths is the library :mod:`pickbus.kin`.
"""
