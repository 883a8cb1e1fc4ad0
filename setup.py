"""Package discovery and the wheel's copies of checkout files (metadata is in pyproject.toml).

Three top-level packages, each a folder of the checkout as it is (no links, no remapping, so the
interpreter, mypy and an import graph see one tree): ``pickbus`` (the library), ``services`` (one
folder a service, on the library) and ``bridge`` (the robot side: sim and gateway, on the library).

The deployment description stays one file at the top level (``compose.yaml``, where docker compose
wants it); the build copies it, with ``compose.two-host.yaml`` and the ``.env`` beside them, into
the built ``pickbus/launch/`` so an installed wheel runs ``pickbus up`` / ``match`` / ``demo`` from
any folder (:func:`pickbus.launch.graph.find_compose`). Nothing is copied into the source tree.
"""

import os

from setuptools import find_packages, setup
from setuptools.command.build_py import build_py

ROOTS = ("pickbus", "services", "bridge")
HERE = os.path.dirname(os.path.abspath(__file__))
#: checkout files the wheel carries as data of pickbus.launch (copied at build time, never committed twice)
LAUNCH_DATA = ("compose.yaml", "compose.two-host.yaml", ".env")


def _packages() -> list[str]:
    return find_packages(where=HERE, include=[f"{root}{tail}" for root in ROOTS for tail in ("", ".*")])


class BuildPy(build_py):
    """build_py, then the top-level LAUNCH_DATA files into the built pickbus/launch/ (not for an
    editable install: a checkout reads its own compose.yaml)."""

    def _launch_data(self) -> list[tuple[str, str]]:
        dest = os.path.join(self.build_lib, "pickbus", "launch")
        return [(os.path.join(HERE, n), os.path.join(dest, n)) for n in LAUNCH_DATA]

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return
        for src, dst in self._launch_data():
            if not os.path.isfile(src):
                raise SystemExit(f"setup.py: {src} is missing: the wheel must carry it (build from a full checkout)")
            self.copy_file(src, dst, preserve_mode=False)

    def get_outputs(self, include_bytecode: bool = True) -> list[str]:
        extra = [] if getattr(self, "editable_mode", False) else [d for _s, d in self._launch_data()]
        return list(super().get_outputs(include_bytecode)) + extra


setup(packages=_packages(), cmdclass={"build_py": BuildPy})
