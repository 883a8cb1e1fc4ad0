"""Typed settings: each service's configuration is one frozen dataclass, read once at its start.

A service declares its settings as a frozen dataclass that derives from :class:`ServiceSettings`
(which brings the bus settings every service takes) and makes each field with :func:`setting`::

    @dataclasses.dataclass(frozen=True)
    class RefereeSettings(ServiceSettings):
        duration: float = setting(240.0, "match length, sim s from sim time 0", env="PICKBUS_DURATION", low=0.0)

Its verb's ``add_arguments`` is ``RefereeSettings.add_arguments`` (one flag per field, named after it
unless ``flag=`` says otherwise; ``--help`` names each flag's variable and default), and its
``run(args)`` starts with ``cfg = RefereeSettings.from_args(args)``: that reads the environment once,
refuses an unknown ``PICKBUS_*`` name (a typo, :func:`pickbus.environment.check`), and gives each
field the first of: its flag, its variable (an empty one counts as unset), its default. Values are
checked where they come from: a variable's text is parsed with the field's type, and a value out of
``choices``, below ``low`` or above ``high``, or a NaN, is a :class:`~pickbus.errors.ConfigError`
naming the flag or the variable and what is valid. Nothing else in the service reads the
environment for these settings; :meth:`Settings.sources` tells where each value came from (what
``pickbus config VERB`` prints: a verb module's ``SETTINGS`` names its class).

Types: ``str``, ``int``, ``float``, ``bool`` (a flag that sets the opposite of the default, or
``const``; a variable reads 1/true/yes/on or 0/false/no/off), ``X | None``, and ``tuple[str, ...]``
(a flag with ``nargs``; a variable is comma-separated). ``parse`` replaces the type's parser (for
both the flag and the variable), e.g. ``max`` for a speed.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import types
import typing
from typing import Any, Callable, ClassVar, Mapping, Sequence, TypeVar, get_type_hints

from pickbus import environment
from pickbus.bus.keys import ARMS
from pickbus.errors import ConfigError

__all__ = ["Settings", "ServiceSettings", "setting", "parse_bool", "parse_list", "LOG_LEVELS", "world_setting",
           "arm_setting", "arms_setting"]


S = TypeVar("S", bound="Settings")

LOG_LEVELS = ("debug", "info", "warning", "error")
_TRUE = ("1", "true", "yes", "on")
_FALSE = ("0", "false", "no", "off")


def parse_bool(text: str) -> bool:
    """``1/true/yes/on`` -> True, ``0/false/no/off`` -> False (any case); ValueError otherwise."""
    t = text.strip().lower()
    if t in _TRUE:
        return True
    if t in _FALSE:
        return False
    raise ValueError(f"not a yes/no value ({'/'.join(_TRUE)} or {'/'.join(_FALSE)})")


def parse_list(text: str) -> tuple[str, ...]:
    """``"a, b,,c"`` -> ``("a", "b", "c")``: a comma-separated list, blanks dropped."""
    return tuple(p.strip() for p in text.split(",") if p.strip())


def setting(default: Any, help: str, *, env: str | None = None, flag: str | None = None,
            short: str | None = None, choices: Sequence[Any] | None = None, low: float | None = None,
            high: float | None = None, parse: Callable[[str], Any] | None = None, nargs: str | None = None,
            const: Any = None, metavar: str | None = None, group: str | None = None,
            positional: bool = False, cli: bool = True) -> Any:
    """A settings field: its default, its help text (units included) and where else it may come from.

    env: the ``PICKBUS_*`` variable that sets it when its flag is not given.
    flag: its long option (default ``--`` + the field name with ``-`` for ``_``); short: e.g. ``-o``.
    choices / low / high: the valid values (checked for the flag, the variable and the default).
    parse: text -> value, for the flag and the variable (default: from the field's type).
    nargs: a list flag (``*`` or ``+``) of a ``tuple[str, ...]`` field. const: what a bool flag sets.
    group: the ``--help`` section. positional: an argument, not an option. cli: False for a
    setting only its variable sets (what a launcher passes a service, e.g. ``PICKBUS_RESTARTS``).
    """
    meta = {"help": help, "env": env, "flag": flag, "short": short, "choices": tuple(choices) if choices else None,
            "low": low, "high": high, "parse": parse, "nargs": nargs, "const": const, "metavar": metavar,
            "group": group, "positional": positional, "cli": cli}
    if env is not None and env not in environment.VARIABLES:
        raise ConfigError(f"setting reads {env}, which pickbus.environment.VARIABLES does not list")
    return dataclasses.field(default=default, metadata=meta)


def _base(tp: Any) -> Any:
    """``X | None`` -> X; anything else unchanged."""
    if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return args[0] if len(args) == 1 else str
    return tp


def _is_seq(tp: Any) -> bool:
    return typing.get_origin(_base(tp)) in (tuple, list)


class Settings:
    """A frozen dataclass of settings (derive, decorate with ``@dataclasses.dataclass(frozen=True)``).

    The value sources of an instance made by :meth:`from_args` are in :meth:`sources`. ``OMIT``:
    inherited fields this one does not take (they keep their defaults, with no flag nor variable).
    """

    OMIT: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def _fields(cls) -> list[tuple[dataclasses.Field[Any], Any]]:
        hints = get_type_hints(cls)
        fs = [(f, hints[f.name]) for f in dataclasses.fields(cls) if f.name not in cls.OMIT]  # type: ignore[arg-type]
        return sorted(fs, key=lambda p: p[0].metadata.get("group") == "bus")  # the bus flags come last

    @staticmethod
    def _flag(f: dataclasses.Field[Any]) -> str:
        m = f.metadata
        if m.get("positional"):
            return f.name
        if not m.get("cli", True):
            return str(m.get("env"))
        return str(m.get("flag") or "--" + f.name.replace("_", "-"))

    @classmethod
    def _parser_of(cls, f: dataclasses.Field[Any], tp: Any) -> Callable[[str], Any]:
        if f.metadata.get("parse") is not None:
            return typing.cast(Callable[[str], Any], f.metadata["parse"])
        base = _base(tp)
        if base is bool:
            return parse_bool
        if _is_seq(tp):
            return parse_list
        if base in (int, float, str):
            return typing.cast(Callable[[str], Any], base)
        raise ConfigError(f"{cls.__name__}.{f.name}: no parser for type {tp!r} (give parse=)")

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        """One flag per field; an absent flag leaves no attribute (so :meth:`from_args` knows)."""
        groups: dict[str, Any] = {}
        for f, tp in cls._fields():
            m = f.metadata
            if not m.get("cli", True):
                continue
            g = m.get("group")
            target: Any = parser
            if g:
                if g not in groups:
                    groups[g] = parser.add_argument_group(g)
                target = groups[g]
            help_text = str(m["help"]).replace("%", "%%")
            extra = [f"env {m['env']}"] if m.get("env") else []
            if f.default not in (None, "", (), False) and not m.get("positional"):
                shown = ",".join(map(str, f.default)) if isinstance(f.default, tuple) else f.default
                extra.append(f"default {shown}")
            if extra:
                help_text += f" ({'; '.join(extra)})"
            kw: dict[str, Any] = {"help": help_text}
            if not m.get("positional"):
                kw["dest"] = f.name
                kw["default"] = argparse.SUPPRESS
            if m.get("metavar"):
                kw["metavar"] = m["metavar"]
            base = _base(tp)
            if base is bool and m.get("parse") is None:
                const = m["const"] if m.get("const") is not None else (not f.default if isinstance(f.default, bool)
                                                                         else True)
                kw.update(action="store_const", const=const)
            else:
                if m.get("nargs"):
                    kw["nargs"] = m["nargs"]
                    if m.get("parse") is not None:
                        kw["type"] = m["parse"]
                else:
                    kw["type"] = cls._parser_of(f, tp)
                if m.get("choices") and _is_seq(tp):  # argparse would test the whole list
                    kw.setdefault("metavar", ",".join(map(str, m["choices"])))
                elif m.get("choices"):
                    kw["choices"] = m["choices"]
            names = [cls._flag(f)] if m.get("positional") else [n for n in (m.get("short"), cls._flag(f)) if n]
            target.add_argument(*names, **kw)

    @classmethod
    def from_args(cls: type[S], args: argparse.Namespace | None = None,
                  environ: Mapping[str, str] | None = None) -> S:
        """The settings from ``args`` (a namespace of :meth:`add_arguments`'s parser; None: no
        flags), ``environ`` (default: this process's, read once now) and the defaults; ConfigError
        on an unknown ``PICKBUS_*`` name or an invalid value (naming its flag or variable)."""
        env = dict(os.environ if environ is None else environ)
        environment.check(env)
        given = vars(args) if args is not None else {}
        values: dict[str, Any] = {}
        sources: dict[str, str] = {}
        for f, tp in cls._fields():
            m = f.metadata
            name = m.get("env")
            if f.name in given:
                value, where = given[f.name], "flag"
                if isinstance(value, list):
                    value = tuple(value)
            elif name and env.get(name, "").strip() != "":
                where = f"env {name}"
                try:
                    value = cls._parser_of(f, tp)(env[name].strip())
                except (ValueError, TypeError, argparse.ArgumentTypeError) as exc:
                    raise ConfigError(f"{name}={env[name]!r}: {exc}") from None
            else:
                value, where = f.default, "default"
            cls._check(f, value, where)
            values[f.name] = value
            sources[f.name] = where
        out = cls(**values)
        object.__setattr__(out, "_sources", sources)  # not a field: equality and repr ignore it
        return out

    @classmethod
    def _check(cls, f: dataclasses.Field[Any], value: Any, where: str) -> None:
        m = f.metadata
        what = {"flag": cls._flag(f), "default": f"{cls.__name__}.{f.name}'s default"}.get(where, where[4:])
        if value is None:
            return
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{what}={value}: not a finite number")
        choices = m.get("choices")
        if choices and isinstance(value, tuple):
            if not value:
                raise ConfigError(f"{what}: empty; give one or more of {', '.join(map(str, choices))}")
            bad = [v for v in value if v not in choices]
            if bad:
                raise ConfigError(f"{what}={','.join(map(str, value))}: {', '.join(map(str, bad))} not one of "
                                  f"{', '.join(map(str, choices))}")
        elif choices and value not in choices:
            raise ConfigError(f"{what}={value!r}: not one of {', '.join(map(str, choices))}")
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            low, high = m.get("low"), m.get("high")
            if (low is not None and value < low) or (high is not None and value > high):
                rng = f"{low if low is not None else '-inf'}..{high if high is not None else 'inf'}"
                raise ConfigError(f"{what}={value}: out of range {rng}")

    def sources(self) -> dict[str, str]:
        """Field -> where its value came from: ``flag``, ``env <variable>`` or ``default``."""
        known: dict[str, str] | None = getattr(self, "_sources", None)
        return dict(known) if known else {f.name: "default" for f in dataclasses.fields(self)}  # type: ignore[arg-type]

    def rows(self) -> list[dict[str, Any]]:
        """Each setting as ``{"name": flag, "value", "source"}`` (``pickbus config``)."""
        src = self.sources()
        out = []
        for f, _tp in type(self)._fields():
            if not f.metadata.get("cli", True) and src.get(f.name) == "default":
                continue  # a launcher's variable that is not set
            value = getattr(self, f.name)
            out.append({"name": type(self)._flag(f), "value": list(value) if isinstance(value, tuple) else value,
                        "source": src.get(f.name, "default")})
        return out


@dataclasses.dataclass(frozen=True)
class ServiceSettings(Settings):
    """The bus settings every service takes (group ``bus`` of its ``--help``).

    None means the bus layer's own default: :class:`pickbus.bus.config.BusConfig` (cell
    ``default``, router ``tcp/127.0.0.1:7447``), :func:`pickbus.log.setup_logging` (info, json), and
    the service's own name.
    """

    cell: str | None = setting(None, "cell name: the key prefix every service of one cell shares (default 'default')",
                               env="PICKBUS_CELL", group="bus")
    router: str | None = setting(None, "router endpoint(s), comma-separated (default tcp/127.0.0.1:7447)",
                                 env="PICKBUS_ROUTER", group="bus")
    name: str | None = setting(None, "service instance name: liveliness token, status key (default the service's)",
                               env="PICKBUS_NAME", group="bus")
    log_level: str | None = setting(None, "log level (default info)", env="PICKBUS_LOG_LEVEL",
                                    choices=LOG_LEVELS, parse=str.lower, group="bus")
    log_format: str | None = setting(None, "log format (default json)", env="PICKBUS_LOG_FORMAT",
                                     choices=("json", "text"), group="bus")
    needs: tuple[str, ...] | None = setting(None, "the services this one depends on, comma-separated, - for none "
                                            "(default the service's own)", env="PICKBUS_NEEDS", group="bus", cli=False)
    restarts: int = setting(0, "how often the launcher restarted this service", env="PICKBUS_RESTARTS", low=0,
                            group="bus", cli=False)
    last_exit: str = setting("", "how the previous run of a restarted service ended", env="PICKBUS_LAST_EXIT",
                             group="bus", cli=False)
    launcher_pid: int = setting(0, "the launcher's pid: the service stops when the launcher is gone",
                                env="PICKBUS_LAUNCHER_PID", low=0, group="bus", cli=False)

    def needs_or(self, default: Sequence[str]) -> tuple[str, ...]:
        """The services this one needs: :attr:`needs` when set (``-`` dropped), else ``default``."""
        if self.needs is None:
            return tuple(default)
        return tuple(n for n in self.needs if n != "-")


def world_setting() -> Any:
    """The ``world`` field: the world config file (``PICKBUS_WORLD``; None: the packaged world)."""
    return setting(None, "world config YAML (default: the packaged challenge world)", env="PICKBUS_WORLD")


def arm_setting(help: str, env: str = "PICKBUS_ARM") -> Any:
    """An ``arm`` field: one arm of the cell, ``blue`` by default."""
    return setting("blue", help, env=env, choices=ARMS)


def arms_setting(help: str) -> Any:
    """An ``arms``/``teams`` field: the cell's arms in play, comma-separated (``PICKBUS_TEAMS``)."""
    return setting(("blue",), help, env="PICKBUS_TEAMS", choices=ARMS)
