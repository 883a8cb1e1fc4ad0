"""Package discovery and the wheel's copies of checkout files (metadata is in pyproject.toml).

The repository keeps ``services/`` and ``bridge/`` at the top level, but installs them under the
``pickbus`` namespace (``pickbus.services``, ``pickbus.bridge``): never a bare ``services`` module.

The deployment description stays one file at the top level (``compose.yaml``, where docker compose
wants it); the build copies it, with ``compose.two-host.yaml`` and the ``.env`` beside them, into
the built ``pickbus/launch/`` so an installed wheel runs ``pickbus up`` / ``match`` / ``demo`` from
any folder (:func:`pickbus.launch.graph.find_compose`). Nothing is copied into the source tree.
"""

import os

from setuptools import find_packages, setup
from setuptools.command.build_py import build_py

ROOTS = {"pickbus": "pickbus", "pickbus.services": "services", "pickbus.bridge": "bridge"}
HERE = os.path.dirname(os.path.abspath(__file__))
#: checkout files the wheel carries as data of pickbus.launch (copied at build time, never committed twice)
LAUNCH_DATA = ("compose.yaml", "compose.two-host.yaml", ".env")


def _packages() -> list[str]:
    found: list[str] = []
    for name, folder in ROOTS.items():
        found.append(name)
        # pickbus/services and pickbus/bridge are links to the top-level folders (so that type
        # checkers and plain imports see one tree); the mapping below installs those folders.
        subs = find_packages(where=folder, exclude=("services", "services.*", "bridge", "bridge.*"))
        found += [f"{name}.{sub}" for sub in subs]
    return found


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


setup(packages=_packages(), package_dir=ROOTS, cmdclass={"build_py": BuildPy})
