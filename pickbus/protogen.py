"""Generate the Python message code in ``pickbus/v1`` from ``proto/pickbus/v1/*.proto``.

``python -m pickbus.protogen`` (= ``make proto``) regenerates; ``--check`` regenerates into a
temporary folder and fails if the committed code differs (a test runs it). The generated code
depends only on the pinned grpcio-tools (protoc) and mypy-protobuf (typed ``.pyi`` stubs)
versions, so it is reproducible.
"""

from __future__ import annotations

import argparse
import filecmp
import sys
import tempfile
from pathlib import Path

__all__ = ["generate", "check", "main", "PROTO_ROOT", "OUT_ROOT"]

REPO = Path(__file__).resolve().parent.parent
PROTO_ROOT = REPO / "proto"
OUT_ROOT = REPO  # proto path pickbus/v1/x.proto -> pickbus/v1/x_pb2.py


def _protos() -> list[Path]:
    found = sorted((PROTO_ROOT / "pickbus" / "v1").glob("*.proto"))
    if not found:  # an installed wheel: the .proto sources are the checkout's, never installed
        raise SystemExit(f"no {PROTO_ROOT}/pickbus/v1/*.proto: pickbus.protogen runs in a source checkout")
    return found


def generate(out_root: Path) -> list[Path]:
    """Run protoc (from grpc_tools) for every .proto; returns the files written."""
    files = [str(p.relative_to(PROTO_ROOT)) for p in _protos()]
    import grpc_tools
    from grpc_tools import protoc

    include = Path(grpc_tools.__file__).parent / "_proto"
    out = out_root / "pickbus" / "v1"
    out.mkdir(parents=True, exist_ok=True)
    plugin = Path(sys.executable).parent / "protoc-gen-mypy"  # from the pinned mypy-protobuf
    if not plugin.is_file():
        raise SystemExit(f"{plugin} not found: install the dev extras (pip install -e '.[dev]')")
    args = [
        "protoc",
        f"-I{PROTO_ROOT}",
        f"-I{include}",
        f"--plugin=protoc-gen-mypy={plugin}",
        f"--python_out={out_root}",
        f"--mypy_out={out_root}",
        *files,
    ]
    rc = protoc.main(args)
    if rc != 0:
        raise SystemExit(f"protoc failed with exit code {rc}")
    init = out / "__init__.py"
    init.write_text('"""Generated protobuf messages of package pickbus.v1 (do not edit; `make proto`)."""\n')
    return sorted(out.glob("*_pb2.py*")) + [init]


def check() -> list[str]:
    """Names of generated files that are stale or missing in the repository (empty = up to date)."""
    stale: list[str] = []
    with tempfile.TemporaryDirectory() as tmp:
        fresh = generate(Path(tmp))
        for f in fresh:
            committed = OUT_ROOT / "pickbus" / "v1" / f.name
            if not committed.is_file() or not filecmp.cmp(f, committed, shallow=False):
                stale.append(f.name)
        want = {f.name for f in fresh}
        for f in (OUT_ROOT / "pickbus" / "v1").glob("*_pb2.py*"):
            if f.name not in want:
                stale.append(f"{f.name} (no .proto)")
    return stale


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--check", action="store_true", help="fail if the committed code is stale")
    a = p.parse_args(argv)
    if a.check:
        stale = check()
        if stale:
            print("stale generated code (run `make proto`): " + ", ".join(stale), file=sys.stderr)
            return 1
        print("generated code is up to date")
        return 0
    for f in generate(OUT_ROOT):
        print(f"wrote {f.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
