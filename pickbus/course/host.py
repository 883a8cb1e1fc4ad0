"""The process that runs a course script: ``python -m pickbus.course.host SCRIPT [-- ARGS...]``.

What the course's ``roslaunch ... final.launch`` gave the script, given here:

- ``sys.path``: the script's folder, then the drop-in modules (:mod:`pickbus.course.compat`:
  ``core``, ``rospy``, ``roslib``, ``tf``, ``geometry_msgs``, ``std_msgs``, ``sensor_msgs``), then the solution's repository root (``PICKBUS_COURSE_ROOT``, else
  :func:`find_root`), so ``from lib.calculateFK import FK`` finds the solution's own code and
  ``core`` is never the solution's ROS copy. The working directory is the script's folder.
- ``input()`` (the "Press ENTER to begin" prompt) starts the match: the session takes the lease
  and the sim's start barrier opens (:meth:`pickbus.course.session.CourseSession.start`). A later
  ``input()`` returns "" at once.
- SIGTERM / SIGINT (the match is over): rospy shutdown (hooks run), then the script is stopped.
- Time: with ``PICKBUS_COURSE_TIME=bus`` (what ``pickbus course run`` sets unless
  ``--wall-time-calls``) the session is made before the script's first line (its main thread
  registered with the lockstep barrier when the node is a participant) and the script's ``time``
  calls and thread waits are put on the bus clock (:mod:`pickbus.course.clock`); unset or ``wall``,
  the script has the real ones.

- Python packages: the script has this interpreter's (pickbus's environment with the ``course``
  extra: numpy, scipy, matplotlib, opencv, transformations). A module it imports that is missing
  stops it with the exact install line (:func:`install_line`: the pinned version of
  ``constraints.txt`` when it has one); a ROS package the layer does not provide is named as such.
  matplotlib draws off screen (``MPLBACKEND=Agg`` unless set): ``plt.show()`` does not block. The
  course machines' numpy 1.x module names numpy 2 made private (``from numpy.lib.polynomial import
  polyder``) import (:mod:`pickbus.course.numpy1`); a missing submodule of an installed package is
  reported as such (its installed version), not with an install line.

- Randomness: ``random`` and numpy's global generator are seeded from the cell and the team
  before the script runs (:func:`_seed_randomness`), so a solution drawing unseeded random numbers
  plays the same match every time (its own seed call overrides this).

When the script ends, ``PICKBUS_COURSE_REPORT`` (if set) gets a JSON object: ``exit_code``,
``error`` (the exception's last line, e.g. which rospy call is not supported), ``started`` (ENTER
came), ``phase``. A script that ended well during the match leaves its session (and so the arm's
lease) in place until the launcher stops the match: the arm holds where the script left it, as on
the course's robot, and nothing happens at a moment that depends on the machine.
"""

from __future__ import annotations

import argparse
import builtins
import json
import os
import runpy
import signal
import sys
import threading
import traceback
import types
from pathlib import Path
from typing import Any

__all__ = ["main", "find_root", "install_line", "missing_module_text", "COMPAT_DIR", "ROS_MODULES", "TIME_ENV",
           "CONSTRAINTS"]

COMPAT_DIR = Path(__file__).resolve().parent / "compat"
#: ROS packages course code may import that the layer does not provide (for a clearer message)
ROS_MODULES = frozenset({"tf", "tf2_ros", "franka_interface", "franka_core_msgs", "geometry_msgs", "sensor_msgs",
                         "std_msgs", "cv_bridge", "rospkg", "roslib", "actionlib", "image_geometry",
                         "gazebo_msgs", "meam520_labs", "trajectory_msgs", "control_msgs", "visualization_msgs"})
#: the ROS packages the layer provides (the drop-in folders of COMPAT_DIR)
PROVIDED = frozenset(p.name for p in COMPAT_DIR.iterdir() if (p / "__init__.py").is_file())
#: the pinned versions of the repository pickbus runs from (``pip install -c constraints.txt``)
CONSTRAINTS = Path(__file__).resolve().parents[2] / "constraints.txt"
#: import name -> the PyPI distribution that provides it, where they differ
DISTRIBUTIONS = {"cv2": "opencv-python-headless", "sklearn": "scikit-learn", "skimage": "scikit-image",
                 "yaml": "PyYAML", "PIL": "pillow", "dateutil": "python-dateutil", "mpl_toolkits": "matplotlib",
                 "open3d": "open3d", "pyrealsense2": "pyrealsense2", "google": "protobuf"}
_state: dict[str, Any] = {"input_calls": 0}
#: ``bus`` (the script's time on the bus clock) or ``wall`` (the default: the real time functions)
TIME_ENV = "PICKBUS_COURSE_TIME"


def find_root(script: Path) -> Path:
    """The solution's repository root: the parent of the ``labs`` folder the script is in (the
    course's layout, ``labs/final/final.py``); else the nearest folder above it with a ``lib``,
    ``core`` or ``.git`` in it (never ``/`` or the home folder); else the script's own folder."""
    here = script.resolve()
    for d in here.parents:
        if d.name == "labs":
            return d.parent
    stop = {Path("/"), Path.home().resolve()}
    for d in here.parents:
        if d in stop:
            break
        if any((d / n).exists() for n in ("lib", "core", ".git")):
            return d
    return here.parent


def _input(prompt: object = "") -> str:
    """The course's ENTER: the first call starts the match; later ones return "" at once."""
    from pickbus.course.session import note, session

    print(prompt, end="", flush=True)
    _state["input_calls"] += 1
    s = session()
    if not s.started:
        note("ENTER: taking the arm and starting the match")
        s.start()
    print(flush=True)
    return ""


def _on_signal(signum: int, frame: types.FrameType | None) -> None:
    from pickbus.course import lifecycle

    lifecycle.shutdown(signal.Signals(signum).name)
    raise SystemExit(0)


def _pins(path: Path = CONSTRAINTS) -> dict[str, str]:
    """``constraints.txt``'s pins: lower-case distribution name (``_`` as ``-``) -> version."""
    out: dict[str, str] = {}
    try:
        lines = path.read_text().splitlines()
    except OSError:
        return out
    for line in lines:
        name, sep, version = line.split("#")[0].strip().partition("==")
        if sep and name and version:
            out[name.strip().lower().replace("_", "-")] = version.strip()
    return out


def install_line(module: str, constraints: Path = CONSTRAINTS) -> str:
    """The command that installs the distribution of top-level ``module`` into this interpreter:
    its pinned version with ``-c constraints.txt`` when ``constraints`` pins it, else unpinned."""
    dist = DISTRIBUTIONS.get(module, module)
    version = _pins(constraints).get(dist.lower().replace("_", "-"))
    if version is not None:
        return f"{sys.executable} -m pip install -c {constraints} {dist}=={version}"
    return f"{sys.executable} -m pip install {dist}"


def _installed_version(name: str) -> str | None:
    """For a dotted ``name`` that is not there although its top-level package is: that package's
    installed version (``?`` when it declares none); None when ``name`` is there or its package is not."""
    import importlib.metadata
    import importlib.util

    top = name.split(".")[0]
    try:
        if name == top or importlib.util.find_spec(top) is None or importlib.util.find_spec(name) is not None:
            return None
    except (ImportError, ValueError):
        return None
    try:
        return importlib.metadata.version(DISTRIBUTIONS.get(top, top))
    except importlib.metadata.PackageNotFoundError:
        return str(getattr(sys.modules.get(top), "__version__", "?"))


def missing_module_text(name: str, constraints: Path = CONSTRAINTS) -> str:
    """What the report says of a module the script imports that is not there: the layer's ROS
    packages; a submodule an installed package lacks (its version: reinstalling would not help);
    or the exact install line."""
    top = name.split(".")[0]
    provided = ", ".join(sorted(PROVIDED))
    if top in PROVIDED:
        return f"the pickbus course layer provides {top} but not {name} (its ROS modules: {provided})"
    if top in ROS_MODULES:
        return f"a ROS package the pickbus course layer does not provide (it provides {provided})"
    version = _installed_version(name)
    if version is not None:
        return (f"{top} {version} is installed but has no module {name}: the script was written "
                f"for another version of {top}")
    line = install_line(top, constraints)
    if " -c " in line:
        return f"install it with: {line}"
    return (f"install it with: {line}  (then pin it for every machine: add it to the `course` extra in "
            f"pyproject.toml and run `make lock`)")


def _error_text(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}"
    if isinstance(exc, ModuleNotFoundError) and exc.name:
        text += f" ({missing_module_text(exc.name)})"
    return text


def _report(code: int, error: str) -> None:
    path = os.environ.get("PICKBUS_COURSE_REPORT", "")
    if not path:
        return
    from pickbus.course.session import current

    s = current()
    out = {"exit_code": code, "error": error, "started": bool(s is not None and s.started),
           "phase": s.phase if s is not None else "not_connected", "input_calls": _state["input_calls"]}
    try:
        Path(path).write_text(json.dumps(out))
    except OSError as exc:
        print(f"[pickbus] cannot write the course report {path}: {exc}", file=sys.stderr, flush=True)


def _join_script_threads() -> None:
    """As the interpreter would at exit: wait for the script's non-daemon threads (until shutdown)."""
    from pickbus.course import lifecycle

    while not lifecycle.is_shutdown():
        alive = [t for t in threading.enumerate() if t is not threading.main_thread() and not t.daemon and t.is_alive()]
        if not alive:
            return
        alive[0].join(timeout=0.2)


def _quiet_signal(signum: int, frame: types.FrameType | None) -> None:
    """After the script: a stop only marks the shutdown (the host is closing anyway)."""
    from pickbus.course import lifecycle

    lifecycle.shutdown(signal.Signals(signum).name)


def _bus_time() -> None:
    """``PICKBUS_COURSE_TIME=bus``: the session first (the script's node; under lockstep the main
    thread registered), then the script's clock (:func:`pickbus.course.clock.install`)."""
    from pickbus.course import clock
    from pickbus.course.session import session

    session()
    clock.register_main()
    clock.install()


def _script_main_over() -> None:
    """The script's main code ended: under lockstep the barrier stops waiting for the main thread."""
    from pickbus.course import clock

    if clock.installed():
        clock.unregister_main()


def _seed_randomness() -> None:
    """Seed ``random`` and numpy's global generator from the cell and team (``PICKBUS_CELL``, the
    ``team`` parameter): a solution that draws unseeded random numbers (a random choice of block)
    plays the same match every time; one that seeds them itself overrides this."""
    import hashlib
    import random

    import numpy as np

    from pickbus.course.params import params

    key = f"{os.environ.get('PICKBUS_CELL', '')}/{params().get('team', '')}"
    seed = int(hashlib.sha256(key.encode()).hexdigest()[:8], 16)
    random.seed(seed)
    np.random.seed(seed)


def _run(script: Path, script_args: list[str], root: Path) -> tuple[int, str]:
    here = os.getcwd()
    rest = [p for p in sys.path if p not in ("", ".", here)]
    sys.path[:] = [str(script.parent), str(COMPAT_DIR), str(root)] + rest
    os.chdir(script.parent)
    sys.argv = [str(script), *script_args]
    builtins.input = _input
    from pickbus.course import numpy1

    numpy1.install()   # the course machines' numpy 1.x module names (numpy.lib.polynomial, ...)
    _seed_randomness()
    os.environ.setdefault("MPLBACKEND", "Agg")   # plt.show() in a headless match: draws nothing, never blocks
    try:
        try:
            runpy.run_path(str(script), run_name="__main__")
        finally:
            _script_main_over()
        _join_script_threads()
        return 0, ""
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        return code, "" if code == 0 else f"SystemExit: {exc.code}"
    except KeyboardInterrupt:
        return 0, ""
    except BaseException as exc:
        traceback.print_exc()
        error = _error_text(exc)
        if isinstance(exc, ModuleNotFoundError):
            print(f"[pickbus] the script needs a module that is not installed: {error}", file=sys.stderr, flush=True)
        return 1, error


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pickbus.course.host",
                                     description="Run a course script with the pickbus course layer.")
    parser.add_argument("script", help="the solution's script, e.g. labs/final/final.py")
    parser.add_argument("args", nargs=argparse.REMAINDER, help="arguments for the script (after --)")
    ns = parser.parse_args(argv)
    script = Path(ns.script).resolve()
    if not script.is_file():
        print(f"[pickbus] no such script: {script}", file=sys.stderr)
        return 2
    root = Path(os.environ["PICKBUS_COURSE_ROOT"]) if os.environ.get("PICKBUS_COURSE_ROOT") else find_root(script)
    script_args = [a for a in ns.args if a != "--"] if ns.args[:1] == ["--"] else list(ns.args)
    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)
    from pickbus.course import lifecycle
    from pickbus.service import watch_launcher

    watch_launcher(lambda: os.kill(os.getpid(), signal.SIGTERM))
    mode = os.environ.get(TIME_ENV, "") or "wall"
    if mode not in ("bus", "wall"):
        print(f"[pickbus] {TIME_ENV}={mode!r}: valid are bus, wall", file=sys.stderr)
        return 2
    code, error = 0, ""
    if mode == "bus":
        try:
            _bus_time()
        except Exception as exc:  # no bus, no team: the script cannot run on the bus clock
            code, error = 1, _error_text(exc)
            print(f"[pickbus] cannot put the script on the bus clock: {error}", file=sys.stderr, flush=True)
    if code == 0:
        code, error = _run(script, script_args, root)
    signal.signal(signal.SIGTERM, _quiet_signal)
    signal.signal(signal.SIGINT, _quiet_signal)
    from pickbus.course.session import current, note

    s = current()
    if s is not None:
        s.phase = "finished" if code == 0 else "failed"
    note(f"the script ended ({'exit code ' + str(code)}{': ' + error if error else ''})")
    _report(code, error)
    if code == 0 and s is not None and s.started and not s.node.clock.closed:
        # the match goes on: keep the session (its token holds the arm's lease) until the launcher
        # stops it, as the course's robot stays put when a script ends; a process gone at a
        # wall-clock moment would brake the arm at a tick that depends on the machine
        note("the arm holds where the script left it until the match ends")
        lifecycle.wait()
    lifecycle.shutdown("the script ended")
    if s is not None:
        s.close()
    return code


if __name__ == "__main__":
    rc = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(rc)  # zenoh's threads must not meet interpreter finalisation (see pickbus.cli.main.entry)
