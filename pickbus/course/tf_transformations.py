"""ROS 1's ``tf.transformations`` (Gohlke's ``transformations.py`` of 2009, as ROS ships it) on
the maintained PyPI ``transformations`` package: every name of ROS's module, with ROS's calling
conventions.

The functions are the package's own; only two conventions of ROS's old copy are kept here:

- Quaternions are ``[x, y, z, w]`` (ROS) where the package uses ``[w, x, y, z]``: the quaternion
  functions (``quaternion_from_euler``, ``euler_from_quaternion``, ``quaternion_matrix``,
  ``quaternion_from_matrix``, ``quaternion_about_axis``, ``quaternion_multiply``,
  ``quaternion_conjugate``, ``quaternion_inverse``, ``quaternion_slerp``, ``random_quaternion``,
  ``Arcball(initial=quaternion)``) take and return ROS's order.
- Arguments ROS passes by position that the package made keyword-only (``pseudo``,
  ``perspective``, ``spin``/``shortestpath``, ``out``) are accepted by position, and
  ``superimposition_matrix``'s ``scaling`` keeps its ROS name.

Inputs and outputs: angles in rad, array-likes in, ``numpy`` arrays out (float64), as in ROS.
The package is imported here: without it (``pip install -c constraints.txt transformations``, the
``course`` extra) importing this module raises ``ModuleNotFoundError`` naming ``transformations``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import transformations as _t
from numpy.typing import ArrayLike

from pickbus.geometry import FloatArray

# the functions whose conventions are ROS's already: the package's own
from transformations import (arcball_constrain_to_axis, arcball_map_to_sphere, arcball_nearest_axis,  # noqa: F401
                             compose_matrix, concatenate_matrices, decompose_matrix, euler_from_matrix, euler_matrix,
                             identity_matrix, inverse_matrix, is_same_transform, orthogonalization_matrix,
                             projection_matrix, random_rotation_matrix, random_vector, reflection_from_matrix,
                             reflection_matrix, rotation_from_matrix, rotation_matrix, scale_from_matrix, scale_matrix,
                             shear_from_matrix, shear_matrix, translation_from_matrix, translation_matrix)
from transformations.transformations import _AXES2TUPLE as _AXES2TUPLE, _EPS as _EPS  # noqa: F401
from transformations.transformations import _NEXT_AXIS as _NEXT_AXIS, _TUPLE2AXES as _TUPLE2AXES  # noqa: F401

__all__ = ["identity_matrix", "translation_matrix", "translation_from_matrix", "reflection_matrix",
           "reflection_from_matrix", "rotation_matrix", "rotation_from_matrix", "scale_matrix", "scale_from_matrix",
           "projection_matrix", "projection_from_matrix", "clip_matrix", "shear_matrix", "shear_from_matrix",
           "decompose_matrix", "compose_matrix", "orthogonalization_matrix", "superimposition_matrix", "euler_matrix",
           "euler_from_matrix", "euler_from_quaternion", "quaternion_from_euler", "quaternion_about_axis",
           "quaternion_matrix", "quaternion_from_matrix", "quaternion_multiply", "quaternion_conjugate",
           "quaternion_inverse", "quaternion_slerp", "random_quaternion", "random_rotation_matrix", "Arcball",
           "arcball_map_to_sphere", "arcball_constrain_to_axis", "arcball_nearest_axis", "vector_norm",
           "unit_vector", "random_vector", "inverse_matrix", "concatenate_matrices", "is_same_transform"]


def _wxyz(q: ArrayLike) -> FloatArray:
    """ROS's ``[x, y, z, w]`` as the package's ``[w, x, y, z]``."""
    a = np.asarray(q, dtype=np.float64)
    if a.shape != (4,):
        raise ValueError(f"a quaternion needs 4 values [x, y, z, w], got {a.tolist()!r}")
    return np.array([a[3], a[0], a[1], a[2]])


def _xyzw(q: ArrayLike) -> FloatArray:
    """The package's ``[w, x, y, z]`` as ROS's ``[x, y, z, w]``."""
    a = np.asarray(q, dtype=np.float64)
    return np.array([a[1], a[2], a[3], a[0]])


def euler_from_quaternion(quaternion: ArrayLike, axes: Any = "sxyz") -> tuple[float, float, float]:
    """Euler angles (rad) of ``quaternion`` ``[x, y, z, w]`` for the axis sequence ``axes``."""
    ai, aj, ak = _t.euler_from_quaternion(_wxyz(quaternion), axes)
    return float(ai), float(aj), float(ak)


def quaternion_from_euler(ai: float, aj: float, ak: float, axes: Any = "sxyz") -> FloatArray:
    """The quaternion ``[x, y, z, w]`` of Euler angles (rad) for the axis sequence ``axes``."""
    return _xyzw(_t.quaternion_from_euler(ai, aj, ak, axes))


def quaternion_about_axis(angle: float, axis: ArrayLike) -> FloatArray:
    """The quaternion ``[x, y, z, w]`` of a rotation by ``angle`` rad about ``axis``."""
    return _xyzw(_t.quaternion_about_axis(angle, axis))


def quaternion_matrix(quaternion: ArrayLike) -> FloatArray:
    """The 4x4 homogeneous rotation matrix of ``quaternion`` ``[x, y, z, w]``."""
    return np.asarray(_t.quaternion_matrix(_wxyz(quaternion)))


def quaternion_from_matrix(matrix: ArrayLike) -> FloatArray:
    """The quaternion ``[x, y, z, w]`` of a rotation matrix (4x4 or 3x3 upper left)."""
    return _xyzw(_t.quaternion_from_matrix(matrix))


def quaternion_multiply(quaternion1: ArrayLike, quaternion0: ArrayLike) -> FloatArray:
    """``quaternion1 * quaternion0`` (both and the result ``[x, y, z, w]``)."""
    return _xyzw(_t.quaternion_multiply(_wxyz(quaternion1), _wxyz(quaternion0)))


def quaternion_conjugate(quaternion: ArrayLike) -> FloatArray:
    return _xyzw(_t.quaternion_conjugate(_wxyz(quaternion)))


def quaternion_inverse(quaternion: ArrayLike) -> FloatArray:
    return _xyzw(_t.quaternion_inverse(_wxyz(quaternion)))


def quaternion_slerp(quat0: ArrayLike, quat1: ArrayLike, fraction: float, spin: int = 0,
                     shortestpath: bool = True) -> FloatArray:
    """Spherical linear interpolation between two ``[x, y, z, w]`` quaternions."""
    return _xyzw(_t.quaternion_slerp(_wxyz(quat0), _wxyz(quat1), fraction, spin, shortestpath=shortestpath))


def random_quaternion(rand: ArrayLike | None = None) -> FloatArray:
    """A uniform random unit quaternion ``[x, y, z, w]`` (``rand``: 3 uniform numbers in [0, 1))."""
    return _xyzw(_t.random_quaternion(rand))


def projection_from_matrix(matrix: ArrayLike, pseudo: bool = False) -> Any:
    return _t.projection_from_matrix(matrix, pseudo=pseudo)


def clip_matrix(left: float, right: float, bottom: float, top: float, near: float, far: float,
                perspective: bool = False) -> FloatArray:
    return np.asarray(_t.clip_matrix(left, right, bottom, top, near, far, perspective=perspective))


def superimposition_matrix(v0: ArrayLike, v1: ArrayLike, scaling: bool = False, usesvd: bool = True) -> FloatArray:
    return np.asarray(_t.superimposition_matrix(v0, v1, scale=scaling, usesvd=usesvd))


def _axis_out(axis: int | None, out: Any) -> dict[str, Any]:
    """The package's compiled functions take no ``axis=None``: only the arguments given."""
    kw: dict[str, Any] = {} if axis is None else {"axis": axis}
    if out is not None:
        kw["out"] = out
    return kw


def vector_norm(data: ArrayLike, axis: int | None = None, out: Any = None) -> Any:
    """The length of ``data`` (along ``axis``; into ``out`` if given)."""
    return _t.vector_norm(data, **_axis_out(axis, out))


def unit_vector(data: ArrayLike, axis: int | None = None, out: Any = None) -> Any:
    """``data`` divided by its length (along ``axis``; into ``out`` if given)."""
    return _t.unit_vector(data, **_axis_out(axis, out))


class Arcball(_t.transformations.Arcball):  # type: ignore[misc]  # the package is untyped
    """The package's virtual trackball; ``initial`` is a rotation matrix or a ROS ``[x, y, z, w]``
    quaternion."""

    def __init__(self, initial: ArrayLike | None = None) -> None:
        if initial is not None and np.asarray(initial).shape == (4,):
            initial = _wxyz(initial)
        super().__init__(initial)

    def setconstrain(self, constrain: bool) -> None:
        """ROS's setter of the package's ``constrain`` property."""
        self.constrain = bool(constrain)

    def getconstrain(self) -> bool:
        """ROS's getter of the package's ``constrain`` property."""
        return bool(self.constrain)
