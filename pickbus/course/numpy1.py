"""The numpy 1.x module names course code imports, on numpy 2.

The course's machines (Ubuntu 20.04, ROS Noetic) had numpy 1.x, where ``numpy.lib.polynomial``,
``numpy.lib.function_base``, ... were importable modules (``from numpy.lib.polynomial import
polyder``). numpy 2.0 made them private (``numpy.lib._polynomial_impl``, the same functions), so
on pickbus's numpy such an import fails although the functions are all there. :func:`install` puts
a finder at the end of ``sys.meta_path`` that makes each old name a module holding its numpy 2
module's names (numpy's own modules untouched); being last, it only answers when numpy itself has
no such module (never on numpy 1.x).
Names numpy 2 removed outright (``np.float``, ``np.product``, ...) are not brought back: numpy's
own error names the replacement.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import types
from collections.abc import Sequence

__all__ = ["NUMPY1_MODULES", "Numpy1Finder", "install"]

#: numpy 1.x module -> the numpy 2 module that holds its code
NUMPY1_MODULES = {f"numpy.lib.{name}": f"numpy.lib._{name}_impl" for name in (
    "arraypad", "arraysetops", "arrayterator", "function_base", "histograms", "index_tricks",
    "nanfunctions", "polynomial", "shape_base", "twodim_base", "type_check", "ufunclike", "utils")}


class _Alias(importlib.abc.Loader):
    """A module of the old name holding the numpy 2 module's names (numpy's own module untouched)."""

    def __init__(self, target: str) -> None:
        self.target = target

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> types.ModuleType | None:
        return None   # the default: a fresh module of the old name

    def exec_module(self, module: types.ModuleType) -> None:
        impl = importlib.import_module(self.target)
        module.__dict__.update({k: v for k, v in vars(impl).items() if not k.startswith("__") or k == "__all__"})


class Numpy1Finder(importlib.abc.MetaPathFinder):
    """Finds the numpy 1.x names of :data:`NUMPY1_MODULES` when numpy's own finder did not."""

    def find_spec(self, fullname: str, path: Sequence[str] | None,
                  target: types.ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        new = NUMPY1_MODULES.get(fullname)
        if new is None or importlib.util.find_spec(new) is None:
            return None
        return importlib.machinery.ModuleSpec(fullname, _Alias(new))


def install() -> None:
    """Put the finder last on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, Numpy1Finder) for f in sys.meta_path):
        sys.meta_path.append(Numpy1Finder())
