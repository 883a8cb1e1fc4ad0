"""``pickbus docs``: write the generated pages of the docs site from the code, or check them.

Four pages of ``docs/`` are generated, never edited by hand, and one block of a fourth:

- ``docs/reference/cli.md``: ``pickbus <verb> --help`` of every verb in :data:`pickbus.cli.main.VERBS`
  (and of each sub-command: ``pickbus course run``, ``pickbus mcap recover``, every ``pickbus bench
  <what>`` of :data:`pickbus.cli.bench.BENCHES`), built in process from the same parsers the CLI runs;
- ``docs/reference/keys.md``: the key table, :func:`pickbus.bus.keys.markdown_table` of
  :data:`pickbus.bus.keys.KEYS` (what ``pickbus keys --markdown`` prints);
- ``docs/reference/bench-results.md``: the tables of the result files in ``bench/``
  (:func:`pickbus.cli.bench_report.report`, what ``pickbus bench report`` prints);
- ``docs/reference/environment.md``: every ``PICKBUS_*`` variable, :data:`pickbus.environment.VARIABLES`
  (what ``pickbus config --variables`` prints);
- the Mermaid graph of ``docs/design/architecture.md`` (between its ``graph:begin`` / ``graph:end``
  markers; the rest of the page is written by hand): :func:`pickbus.cli.graph.mermaid` of the
  ``match`` deployment of the checkout's ``compose.yaml``, from the wiring each service declares
  (:mod:`pickbus.launch.wiring`), with compose's own defaults for every ``${VAR}``.

The help is rendered at a fixed width with every ``PICKBUS_*`` variable unset (several defaults come
from the environment), so the pages are the same on every machine. ``tests/unit/test_docs.py`` fails
when a page differs from what this module generates; ``make docs`` writes them, then builds the site.
"""

from __future__ import annotations

import argparse
import contextlib
import html
import sys
from pathlib import Path
from typing import Iterator

from pickbus import environment

HELP = ("Write the generated pages of the docs site (the CLI reference, the key table, the architecture graph); "
        "--check compares.")

#: repository root: pickbus/cli/docs.py -> the checkout (an editable install; a wheel carries no docs:
#: ``run`` then says so)
REPO = Path(__file__).resolve().parents[2]
CLI_PAGE = "docs/reference/cli.md"
KEYS_PAGE = "docs/reference/keys.md"
ENV_PAGE = "docs/reference/environment.md"
BENCH_PAGE = "docs/reference/bench-results.md"
ARCH_PAGE = "docs/design/architecture.md"
#: the deployment of compose.yaml the architecture page draws
ARCH_PROFILES = ("match",)
GRAPH_BEGIN = "<!-- graph:begin"
GRAPH_END = "<!-- graph:end -->"
#: characters per line of the rendered help (argparse would otherwise follow the terminal's width)
HELP_WIDTH = 100


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--check", action="store_true",
                        help="write nothing; exit 1 naming the pages that differ from the code")
    parser.add_argument("--root", type=Path, default=REPO,
                        help="repository root holding docs/ (default: this checkout)")


def run(args: argparse.Namespace) -> int:
    root: Path = args.root
    if not (root / ARCH_PAGE).is_file() or not (root / "compose.yaml").is_file():
        from pickbus.errors import ConfigError

        raise ConfigError(f"pickbus docs works on a source checkout: it needs {ARCH_PAGE} and compose.yaml under "
                          f"{root} (an installed wheel carries no docs); pass --root CHECKOUT")
    if args.check:
        bad = stale(root)
        for rel in bad:
            print(f"{rel} is stale: run `pickbus docs`", file=sys.stderr)
        return 1 if bad else 0
    for rel in write(root):
        print(f"wrote {rel}")
    return 0


def pages(root: Path = REPO) -> dict[str, str]:
    """Every generated page under ``root``: repository-relative path -> its text."""
    return {CLI_PAGE: cli_page(), KEYS_PAGE: keys_page(), ENV_PAGE: environment_page(),
            BENCH_PAGE: bench_page(root), ARCH_PAGE: architecture_page(root)}


def write(root: Path = REPO) -> list[str]:
    """Write the pages that differ under ``root``; the paths written."""
    written = []
    for rel, text in pages(root).items():
        path = root / rel
        if not path.exists() or path.read_text() != text:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
            written.append(rel)
    return written


def stale(root: Path = REPO) -> list[str]:
    """The generated pages under ``root`` that are missing or differ from the code."""
    return [rel for rel, text in pages(root).items()
            if not (root / rel).exists() or (root / rel).read_text() != text]


def keys_page() -> str:
    from pickbus.bus.keys import markdown_table

    return "\n".join([
        "# Key table",
        "",
        _GENERATED.format(source="`KEYS` in `pickbus/bus/keys.py`"),
        "",
        "The contract between the services: every key, its message type, direction (`pub`, `sub`, `query`,",
        "`token`), rate and time basis, traffic class (`qos`), producer and units. `<cell>`, `<arm>`,",
        "`<service>` and `<topic>` are filled in when an endpoint is declared from its row (see",
        "[The bus](bus.md)). `pickbus keys --markdown` prints the same table.",
        "",
        "<!-- keys:begin -->",
        markdown_table(),
        "<!-- keys:end -->",
        "",
    ])


def bench_page(root: Path = REPO) -> str:
    from pickbus.cli.bench_report import report

    return report(root / "bench")


def environment_page() -> str:
    from pickbus.environment import VARIABLES

    return "\n".join([
        "# Environment variables",
        "",
        _GENERATED.format(source="`VARIABLES` in `pickbus/environment.py`"),
        "",
        "Every `PICKBUS_*` variable pickbus reads. A service reads its environment once, at its start, into",
        "its typed settings (`pickbus.settings`: a variable sets a flag's value when the flag is not given;",
        "`pickbus VERB --help` names them; a bad value is refused naming the variable), and refuses a",
        "`PICKBUS_*` name that is not in this table, with the closest valid names (a typo would otherwise",
        "be ignored). `pickbus config VERB [FLAGS]` prints a verb's effective settings and where each came",
        "from (a flag, a variable, the default); `pickbus config --variables` prints this table.",
        "",
        "| variable | what it sets |",
        "|---|---|",
        *(f"| `{name}` | {_cell(what)} |" for name, what in VARIABLES.items()),
        "",
    ])


def architecture_page(root: Path = REPO) -> str:
    """``docs/design/architecture.md`` under ``root`` with its graph block generated (ConfigError when
    the page lacks the markers)."""
    from pickbus.cli.graph import mermaid
    from pickbus.errors import ConfigError
    from pickbus.launch.wiring import Deployment, deployments, wire

    text = (root / ARCH_PAGE).read_text()
    begin, end = text.find(GRAPH_BEGIN), text.find(GRAPH_END)
    if begin < 0 or end < begin:
        raise ConfigError(f"{ARCH_PAGE}: no {GRAPH_BEGIN} ... {GRAPH_END} block for the graph")
    begin = text.index("\n", begin) + 1
    compose = root / "compose.yaml"
    dep = next((d for d in deployments(compose) if d.profiles == ARCH_PROFILES), Deployment(ARCH_PROFILES))
    return text[:begin] + "```mermaid\n" + mermaid(wire(compose, dep, {})) + "```\n" + text[end:]


def cli_page() -> str:
    from pickbus.cli.bench import BENCHES
    from pickbus.cli.main import VERBS

    with _no_pickbus_env():
        parsers = {verb: _verb_parser(verb) for verb in VERBS}
        benches = {what: _verb_parser(what, bench=True) for what in BENCHES}
    out = [
        "# Command line: `pickbus`",
        "",
        _GENERATED.format(source="the verb table `VERBS` in `pickbus/cli/main.py` and each verb's parser"),
        "",
        "Every verb is `pickbus VERB [flags]`; `pickbus VERB --help` prints what is below. Flags can also",
        "come from `PICKBUS_*` environment variables where the help says so (the defaults shown are those",
        "with none set).",
        "",
        "| verb | what |",
        "|---|---|",
    ]
    out += [f"| [`{verb}`](#{_anchor(verb)}) | {_cell(help_text)} |" for verb, (_, help_text) in VERBS.items()]
    for verb, parser in parsers.items():
        out += ["", f"## pickbus {verb}", "", _cell(VERBS[verb][1]) + ".", "", *_help_block(parser)]
        for name, sub in _subcommands(parser):
            out += ["", f"### pickbus {verb} {name}", "", *_help_block(sub)]
        if verb == "bench":
            for what, bench in benches.items():
                out += ["", f"### pickbus bench {what}", "", *_help_block(bench)]
    return "\n".join(out) + "\n"


_GENERATED = ("<!-- generated by `pickbus docs` (pickbus/cli/docs.py) from {source}: do not edit; "
              "run `pickbus docs` (tests/unit/test_docs.py fails when this page is stale) -->")


def _anchor(verb: str) -> str:
    """The heading id MkDocs gives ``## pickbus <verb>``."""
    return f"pickbus-{verb}"


def _cell(text: str) -> str:
    """Plain text for a Markdown table cell or paragraph: ``<what>`` is not an HTML tag, ``|`` splits no cell."""
    return html.escape(text, quote=False).replace("|", "\\|")


def _formatter(prog: str) -> argparse.HelpFormatter:
    return argparse.HelpFormatter(prog, width=HELP_WIDTH)


def _verb_parser(name: str, bench: bool = False) -> argparse.ArgumentParser:
    """The parser ``pickbus <name>`` (or ``pickbus bench <name>``) builds, as main() and bench.run() do."""
    from pickbus.cli.bench import bench_parser
    from pickbus.cli.main import verb_parser

    return (bench_parser if bench else verb_parser)(name, formatter_class=_formatter)[1]


def _subcommands(parser: argparse.ArgumentParser) -> list[tuple[str, argparse.ArgumentParser]]:
    found: list[tuple[str, argparse.ArgumentParser]] = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                sub.formatter_class = _formatter
                found.append((name, sub))
    return found


def _help_block(parser: argparse.ArgumentParser) -> list[str]:
    return ["```text", parser.format_help().rstrip(), "```"]


@contextlib.contextmanager
def _no_pickbus_env() -> Iterator[None]:
    """Unset every ``PICKBUS_*`` variable meanwhile: the help's defaults are the code's, not this shell's."""
    with environment.replaced(environment.without_ours()):
        yield