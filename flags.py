"""Typed argparse converters, the one place command-line values are checked.

Every numeric flag of every command is typed with `Int` or `Float` (finite, within
declared bounds: no NaN, no infinity, no count so large it hangs), comma lists with
`Numbers`, outputs with `output_file`/`output_folder`/`output_path`; a value out of
range ends the command at parse time with one line and exit code 2.
`check_outputs` (called by `cli.main`) refuses any output that is one of the inputs.

A command's flags are declared once, as the fields of its options dataclass (`flag`):
`add_flags` derives the argparse arguments from them and `options_from` builds the
options from the parsed namespace, so no flag is written again in a mapping.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

from .errors import UsageError

#: The help of every LOG argument: what is searched, and what a bad file does.
LOGS_HELP = (
    "log files or folders (searched recursively); every file is checked first, and one that is "
    "not a log stops the command before any work, naming it"
)

#: Upper bound of plain counts (steps, episodes): beyond it a run cannot end.
MAX_COUNT = 10**9


class Int:
    """An integer in [lo, hi]: `type=Int(1, 64)`."""

    kind = int

    def __init__(self, lo: int, hi: int = MAX_COUNT) -> None:
        self.lo, self.hi = lo, hi

    def accepts(self, value: float) -> bool:
        return self.lo <= value <= self.hi

    def describe(self) -> str:
        return f"an integer in {self.lo}..{self.hi}"

    def __call__(self, text: str) -> int:
        try:
            value = int(text.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {self.describe()}, got {text!r}") from None
        if not self.accepts(value):
            raise argparse.ArgumentTypeError(f"expected {self.describe()}, got {text}")
        return value

    def __repr__(self) -> str:
        return f"Int({self.lo}, {self.hi})"


class Float:
    """A finite number within bounds; `lo_open`/`hi_open` leave an end out:
    `type=Float(0, 10, lo_open=True)` is 0 < x <= 10."""

    kind = float

    def __init__(self, lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False) -> None:
        self.lo, self.hi, self.lo_open, self.hi_open = lo, hi, lo_open, hi_open

    def accepts(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        above = value > self.lo if self.lo_open else value >= self.lo
        below = value < self.hi if self.hi_open else value <= self.hi
        return above and below

    def describe(self) -> str:
        return f"a number {'>' if self.lo_open else '>='} {self.lo:g} and {'<' if self.hi_open else '<='} {self.hi:g}"

    def __call__(self, text: str) -> float:
        try:
            value = float(text.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {self.describe()}, got {text!r}") from None
        if not self.accepts(value):
            raise argparse.ArgumentTypeError(f"expected {self.describe()}, got {text}")
        return value

    def __repr__(self) -> str:
        return f"Float({self.lo}, {self.hi})"


class Numbers:
    """A comma-separated list of `item` values, `count` of them if given: `0,1.25,-0.4`."""

    def __init__(self, item: Int | Float, *, count: int | None = None, max_items: int = 64) -> None:
        self.item, self.count, self.max_items = item, count, max_items

    def __call__(self, text: str) -> tuple[Any, ...]:
        parts = [p for p in text.split(",") if p.strip()]
        if not parts or (self.count is not None and len(parts) != self.count) or len(parts) > self.max_items:
            n = f"{self.count}" if self.count is not None else f"1..{self.max_items}"
            raise argparse.ArgumentTypeError(
                f"expected {n} comma-separated values, each {self.item.describe()}, got {text!r}"
            )
        return tuple(self.item(p) for p in parts)


class Duration(Float):
    """A positive duration in seconds, or with a unit: `1800`, `30m`, `1.5h`."""

    UNITS = {"": 1, "s": 1, "m": 60, "h": 3600}

    def __init__(self, hi: float = 10**7) -> None:
        super().__init__(0, hi, lo_open=True)

    def describe(self) -> str:
        return f"a duration like 1800, 30m or 1.5h, above 0 and at most {self.hi:g} s"

    def __call__(self, text: str) -> float:
        t = text.strip().lower()
        unit = t[-1:] if t[-1:] in ("s", "m", "h") else ""
        try:
            value = float(t[: len(t) - len(unit)]) * self.UNITS[unit]
        except ValueError:
            value = math.nan
        if not self.accepts(value):
            raise argparse.ArgumentTypeError(f"expected {self.describe()}, got {text!r}")
        return value


# Common kinds, named once.
PORT = Int(0, 65535)
"""A TCP port; 0 asks for any free one."""
SEED = Int(0, 2**63 - 1)
COUNT = Int(1)
NON_NEGATIVE = Int(0)
SECONDS = Float(0, 10**7, lo_open=True)
"""A positive duration, at most about 115 days."""
FRACTION = Float(0, 1, hi_open=True)
LEARNING_RATE = Float(0, 10, lo_open=True)
HERTZ = Float(0, 1000, lo_open=True)
JPEG_QUALITY = Int(1, 100)
THREADS = Int(1, 1024)


def name_list(text: str) -> list[str]:
    """A comma-separated list of names (`head,chest`); blanks are dropped."""
    return [c.strip() for c in text.split(",") if c.strip()]


class Endpoint:
    """A zenoh endpoint `PROTO/HOST:PORT` (`tcp/127.0.0.1:7447`, `tls/[::1]:7447`), its
    port in `lo_port`..65535 (0 asks a listener for any free port); unix sockets have a path."""

    def __init__(self, lo_port: int) -> None:
        self.port = Int(lo_port, 65535)

    def __call__(self, text: str) -> str:
        proto, sep, rest = text.partition("/")
        address = rest.split("#", 1)[0].split("?", 1)[0]
        if proto.startswith("unixsock") and sep and address:
            return text
        host, colon, port = address.rpartition(":")
        if not sep or proto not in ("tcp", "tls", "udp", "quic", "ws") or not colon or not host.strip("[]"):
            raise argparse.ArgumentTypeError(f"expected an endpoint like tcp/127.0.0.1:7447, got {text!r}")
        try:
            self.port(port)
        except argparse.ArgumentTypeError:
            raise argparse.ArgumentTypeError(f"{text!r}: the port must be {self.port.lo}..65535") from None
        return text


LISTEN = Endpoint(0)
CONNECT = Endpoint(1)


class _Output:
    """Marks a flag as an output: `cli.main` checks it against the inputs."""

    def __init__(self, kind: str) -> None:
        self.kind = kind

    def __call__(self, text: str) -> Path:
        if not text.strip():
            raise argparse.ArgumentTypeError("expected a path, got an empty string")
        return Path(text)

    def __repr__(self) -> str:
        return f"output_{self.kind}"


output_file = _Output("file")
output_folder = _Output("folder")
output_path = _Output("path")
"""A file or a folder, as the command decides (convert: a log or a bag)."""


# -- options dataclasses as flags ----------------------------------------------------------

_FLAG = "legnav.flag"
_Options = TypeVar("_Options")


def flag(
    *names: str,
    default: Any = dataclasses.MISSING,
    help: str | None = None,
    type: Callable[[str], Any] | None = None,
    metavar: str | None = None,
    nargs: str | None = None,
    choices: tuple[Any, ...] | None = None,
    positional: bool = False,
    first: bool = False,
) -> Any:
    """A dataclass field that is also a flag of the command the dataclass configures.

    `names` as for `add_argument` (default `--field-name`); no default makes it required; a
    bool is a switch (`store_true`, or `store_false` when it defaults to True, as
    `progress: bool = flag("--quiet", default=True)`). `help` may say `%(default)s`, so a
    default is written once, in the field. `first` lists the flag before the inherited ones
    (a command's own inputs). A subclass that only redeclares the field (`steps: int = 3000`,
    or `flag(help=...)`) keeps the rest of the base's flag."""
    given = {
        "names": names or None,
        "help": help,
        "type": type,
        "metavar": metavar,
        "nargs": nargs,
        "choices": choices,
        "positional": positional or None,
        "first": first or None,
    }
    return dataclasses.field(default=default, metadata={_FLAG: {k: v for k, v in given.items() if v is not None}})


def _flag_fields(cls: type) -> list[tuple[dataclasses.Field[Any], dict[str, Any]]]:
    """The flag fields of `cls` in `--help` order, each with its flag merged over the bases'."""
    out = []
    for f in dataclasses.fields(cls):
        spec: dict[str, Any] = {}
        for base in reversed(cls.__mro__):
            own = getattr(base, "__dataclass_fields__", {}).get(f.name)
            if own is not None:
                spec.update(own.metadata.get(_FLAG, {}))
        if spec:
            out.append((f, spec))
    return sorted(out, key=lambda fs: not fs[1].get("first"))


def add_flags(parser: argparse.ArgumentParser, cls: type) -> None:
    """One argument per flag field of the options dataclass `cls`, stored under the field's name."""
    for f, spec in _flag_fields(cls):
        kw = {k: spec[k] for k in ("help", "type", "metavar", "nargs", "choices") if k in spec}
        names = spec.get("names") or ("--" + f.name.replace("_", "-"),)
        if spec.get("positional"):
            parser.add_argument(f.name, **kw)
        elif isinstance(f.default, bool):
            parser.add_argument(*names, dest=f.name, action="store_false" if f.default else "store_true", **kw)
        else:
            # argparse would name the value after the flag (--time-limit: TIME_LIMIT), not the field
            if "choices" not in kw:  # a choice flag shows its choices, as argparse's own
                kw.setdefault("metavar", names[-1].lstrip("-").replace("-", "_").upper())
            required = f.default is dataclasses.MISSING
            parser.add_argument(*names, dest=f.name, required=required, default=None if required else f.default, **kw)


def options_from(cls: type[_Options], args: argparse.Namespace) -> _Options:
    """The options `cls` from the flags `add_flags` declared; its other fields keep their defaults."""
    return cls(**{f.name: getattr(args, f.name) for f, _ in _flag_fields(cls)})


def chosen_actions(parser: argparse.ArgumentParser, args: argparse.Namespace) -> list[argparse.Action]:
    """The actions of the (sub)command `args` was parsed for, with those of its parents."""
    actions: list[argparse.Action] = []
    while True:
        actions.extend(parser._actions)
        sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
        name = getattr(args, sub.dest, None) if sub is not None else None
        if sub is None or name is None or name not in sub.choices:
            return actions
        parser = sub.choices[name]


def _paths(value: Any) -> Iterator[Path]:
    items = value if isinstance(value, (list, tuple)) else [value]
    for v in items:
        if isinstance(v, (str, Path)) and str(v).strip():
            yield Path(v)


def check_outputs(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Refuse an output that is one of the inputs (`--force` or not), that holds an
    input (an output folder), that is a folder where a file is written or a file
    where a folder is; create an output's missing parent folders."""
    from .outputs import inside, same_file

    actions = chosen_actions(parser, args)
    outputs = [(a, p) for a in actions if isinstance(a.type, _Output) for p in _paths(getattr(args, a.dest, None))]
    inputs = [
        p
        for a in actions
        if not isinstance(a.type, _Output) and a.dest not in ("help", "version")
        for p in _paths(getattr(args, a.dest, None))
        if p.exists()
    ]
    for action, out in outputs:
        flag = action.option_strings[-1] if action.option_strings else action.dest
        for src in inputs:
            if same_file(out, src) or inside(src, out) and out.is_dir():
                raise UsageError(f"{flag} {out}: is the input {src}; an output never replaces an input")
        kind = getattr(action.type, "kind", None)
        if kind == "file" and out.is_dir():
            raise UsageError(f"{flag} {out}: is a folder; give a file name")
        if kind == "folder" and out.exists() and not out.is_dir():
            raise UsageError(f"{flag} {out}: is a file; give a folder")
        parent = out.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise UsageError(f"{flag} {out}: cannot create its folder {parent}: {e.strerror}") from None


def command_group(sub: Any, name: str, help: str) -> tuple[argparse.ArgumentParser, Any]:
    """`legnav NAME SUBCOMMAND ...`, shared by packages: the first caller creates the
    group, later callers get the same (parser, subparsers) to add their own to.

    >>> parser, group = command_group(sub, "train", "train models from log folders")
    >>> group.add_parser("fdn", help=...)
    """
    groups = sub.__dict__.setdefault("_legnav_groups", {})
    if name not in groups:
        parser = sub.add_parser(name, help=help, description=help)
        groups[name] = (parser, parser.add_subparsers(dest=f"{name}_command", metavar="SUBCOMMAND"))
        parser.set_defaults(func=lambda args, p=parser: (p.print_help(), 2)[1])
    return groups[name]
