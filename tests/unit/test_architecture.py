"""Layering of the code base, read from the import statements (``ast``) of every module.

Layers: the library (``pickbus/`` without ``cli/``, ``launch/``, ``testing/`` and ``bench/``: bus,
client, world, ``kin``, ``geometry``, ``mcap`` ...) never imports a service; services use the
library and never each other; the bridge imports no service. The test rigs (``pickbus.testing``)
are imported only by the rigs themselves and the benchmarks (``pickbus.bench``), never by production
code; the benchmarks are not production code (they stand on the rigs and may measure a service's
internals) and nothing in the package imports them (``pickbus bench`` finds them by name). The
tests use the rigs, never a bench, and no service folder holds a bench. The repository folders
``services/`` and ``bridge/`` are the top-level packages ``services`` / ``bridge``, as
checked out (setup.py: no links, no remapping); imports inside function bodies count too. No module imports itself back through others
(no circle of imports between files; imports under ``if TYPE_CHECKING:`` never run and are not counted).
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path
from typing import Callable, NamedTuple

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: repository folder -> installed package name
PACKAGES = {"pickbus": "pickbus", "services": "services", "bridge": "bridge"}

class Import(NamedTuple):
    path: str  # repository-relative file
    module: str  # importing module (dotted, installed name)
    target: str  # imported module (dotted, absolute)
    line: int
    typing_only: bool = False  # inside ``if TYPE_CHECKING:`` (never runs)


def _typing_lines(tree: ast.AST) -> set[int]:
    """Line numbers of the statements inside ``if TYPE_CHECKING:`` blocks."""
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            for stmt in node.body:
                lines.update(range(stmt.lineno, (stmt.end_lineno or stmt.lineno) + 1))
    return lines


def _module_name(path: Path) -> tuple[str, bool]:
    """(installed dotted name, is a package __init__) of a repository .py file."""
    rel = path.relative_to(ROOT)
    parts = list(rel.with_suffix("").parts)
    is_pkg = parts[-1] == "__init__"
    if is_pkg:
        parts = parts[:-1]
    return ".".join([PACKAGES[parts[0]], *parts[1:]]), is_pkg


def _imports(path: Path) -> list[Import]:
    module, is_pkg = _module_name(path)
    package = module if is_pkg else module.rpartition(".")[0]
    rel = str(path.relative_to(ROOT))
    out: list[Import] = []
    tree = ast.parse(path.read_text(), str(path))
    typing_only = _typing_lines(tree)
    for node in ast.walk(tree):
        t = node.lineno in typing_only if isinstance(node, (ast.Import, ast.ImportFrom)) else False
        if isinstance(node, ast.Import):
            out += [Import(rel, module, a.name, node.lineno, t) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            out.append(Import(rel, module, target, node.lineno, t))
            # "from services import perception" imports the subpackage
            out += [Import(rel, module, f"{target}.{a.name}", node.lineno, t) for a in node.names if a.name != "*"]
    return out


def _all_imports() -> list[Import]:
    files = [p for folder in PACKAGES for p in sorted((ROOT / folder).rglob("*.py"))
             if not p.relative_to(ROOT).parts[:2] == ("pickbus", "v1")]  # generated protobuf code
    return [imp for p in files for imp in _imports(p)]


@functools.cache
def imports() -> list[Import]:
    """Every import of the code base, scanned once, by the first test that asks (not at collection:
    parsing 300 files took 2.5 s of every pytest process that collected this file)."""
    return _all_imports()


def _under(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def _service_of(module: str) -> str | None:
    """``services.<name>`` of a module inside a service package, else None."""
    parts = module.split(".")
    return ".".join(parts[:2]) if len(parts) >= 2 and parts[0] == "services" else None


def _report(bad: list[Import]) -> str:
    return "\n".join(f"{b.path}:{b.line}: {b.module} imports {b.target}" for b in bad)


def _violations(rule: Callable[[Import], bool]) -> list[Import]:
    """The imports ``rule`` refuses (no exceptions: the layering has no known violation)."""
    return [i for i in imports() if rule(i)]


def test_the_scan_sees_the_code_base() -> None:
    """Guard against a vacuous pass: the scan finds the known layers and their imports."""
    modules = {i.module for i in imports()}
    assert {"pickbus.kin.ik.production", "services.kinematics.service", "bridge.sim.node",
            "pickbus.mcap.writer", "services.recorder.recorder"} <= modules
    assert any(i.module == "services.kinematics.service" and i.target == "pickbus.kin" for i in imports())
    assert any(i.module == "services.recorder.recorder" and i.target == "pickbus.mcap.writer" for i in imports())
    relative = [i for i in imports() if i.module == "pickbus.kin.ik.production" and i.target == "pickbus.kin.ik.base"]
    assert relative, "relative imports are resolved to absolute module names"


def test_services_never_import_each_other() -> None:
    bad = _violations(lambda i: (a := _service_of(i.module)) is not None
                      and (b := _service_of(i.target)) is not None and a != b)
    assert not bad, "a service imports another service (use the library or pickbus.client):\n" + _report(bad)


def _library(module: str) -> bool:
    """Library code: pickbus/ without the CLI, the launcher, the test rigs and the benchmarks."""
    return (_under(module, "pickbus") and not any(_under(module, p) for p in (
        "pickbus.cli", "pickbus.launch", "pickbus.testing", "pickbus.bench")))


def test_the_library_never_imports_a_service() -> None:
    bad = _violations(lambda i: _library(i.module) and _under(i.target, "services"))
    assert not bad, "library code imports a service:\n" + _report(bad)


def test_the_library_never_imports_the_bridge() -> None:
    bad = _violations(lambda i: _library(i.module) and _under(i.target, "bridge"))
    assert not bad, "library code imports the bridge:\n" + _report(bad)


def test_the_tree_has_no_links() -> None:
    """Every package is a folder as checked out (a link would show a tool half the tree, or one
    module under two names)."""
    links = [str(p.relative_to(ROOT)) for folder in PACKAGES for p in (ROOT / folder).rglob("*") if p.is_symlink()]
    assert not links, "links in the package tree: " + ", ".join(links)


def test_the_bridge_never_imports_a_service() -> None:
    bad = _violations(lambda i: _under(i.module, "bridge") and _under(i.target, "services"))
    assert not bad, "the bridge imports a service:\n" + _report(bad)


@pytest.mark.parametrize("lib", ["pickbus.kin", "pickbus.geometry"])
def test_the_maths_has_no_bus_code(lib: str) -> None:
    bus = ("pickbus.bus", "pickbus.client", "pickbus.service", "zenoh")
    bad = _violations(lambda i: _under(i.module, lib) and any(_under(i.target, b) for b in bus))
    assert not bad, f"{lib} imports bus code:\n" + _report(bad)


def test_production_code_never_imports_the_test_rigs() -> None:
    """pickbus.testing is imported by pickbus.testing and the benchmarks (pickbus.bench, not
    production code), by nothing else in the package."""
    bad = _violations(lambda i: _under(i.target, "pickbus.testing")
                      and not (_under(i.module, "pickbus.testing") or _under(i.module, "pickbus.bench")))
    assert not bad, "production code imports pickbus.testing:\n" + _report(bad)


def test_nothing_in_the_package_imports_a_benchmark() -> None:
    """The benchmarks are leaves: ``pickbus bench`` finds them by name (pickbus.cli.bench.BENCHES)."""
    bad = _violations(lambda i: _under(i.target, "pickbus.bench") and not _under(i.module, "pickbus.bench"))
    assert not bad, "a module outside pickbus.bench imports a benchmark:\n" + _report(bad)


def _test_imports() -> list[Import]:
    out: list[Import] = []
    for path in sorted((ROOT / "tests").rglob("*.py")):
        rel = str(path.relative_to(ROOT))
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                out += [Import(rel, rel, a.name, node.lineno) for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level:
                out.append(Import(rel, rel, node.module or "", node.lineno))
                out += [Import(rel, rel, f"{node.module}.{a.name}", node.lineno) for a in node.names]
    return out


def test_no_test_imports_a_benchmark() -> None:
    """Tests use the rigs (pickbus.testing), never a bench (``from pickbus import bench`` counts)."""
    imports = _test_imports()
    assert any(i.target == "pickbus.testing.match_runner" for i in imports), "the scan sees the tests' imports"
    bad = [i for i in imports if _under(i.target, "pickbus.bench")]
    assert not bad, "a test imports a benchmark (move what it needs to pickbus.testing):\n" + _report(bad)


def test_no_service_folder_holds_a_bench() -> None:
    services = [p for p in sorted((ROOT / "services").iterdir()) if (p / "__init__.py").exists()]
    assert len(services) >= 5, "the scan sees the service folders"
    bad = [str(p.relative_to(ROOT)) for s in services for p in [*s.rglob("bench.py"), *s.rglob("bench_*.py")]]
    assert not bad, "benchmarks live in pickbus/bench/, not in a service folder: " + ", ".join(bad)


def _runtime_graph() -> dict[str, set[str]]:
    """module -> the modules of the tree it imports when it runs (function bodies included, type-only
    imports not; ``from pkg import submodule`` is an edge to the submodule only: the package's
    ``__init__`` runs first whatever imports it)."""
    modules = {i.module for i in imports()}
    by_stmt: dict[tuple[str, int], list[Import]] = {}
    for i in imports():
        by_stmt.setdefault((i.path, i.line), []).append(i)
    graph: dict[str, set[str]] = {}
    for i in imports():
        if i.typing_only or i.target not in modules or i.target == i.module:
            continue
        names = [j.target for j in by_stmt[(i.path, i.line)] if j.target.startswith(i.target + ".")]
        if names and all(n in modules for n in names):
            continue  # only submodules of that package: their edges count, not the package's
        graph.setdefault(i.module, set()).add(i.target)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph.get(root, ()))))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    x = stack.pop()
                    on.discard(x)
                    comp.append(x)
                    if x == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def test_no_circle_of_imports_between_modules() -> None:
    cycles = _cycles(_runtime_graph())
    assert not cycles, "modules that import each other (in a circle):\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_the_cycle_finder_sees_a_circle() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]

