"""Bounded reading of JSON and YAML configuration files.

Configuration files (fault files, object descriptions, session files) come from users and are
small. The standard parsers trust their input: deep nesting exhausts the interpreter's stack
(``RecursionError``), a 5000-digit integer trips Python's int conversion limit (a bare
``ValueError``), a YAML alias bomb expands to millions of values, and a folder or a device in
place of a file fails with an ``OSError`` far from the option that named it. Everything here
refuses such input with a :class:`ConfigFileError` whose one-line message names the file and,
where it can, the field:

- at most ``max_bytes`` bytes, read from a regular file (not a folder, FIFO or device);
- UTF-8 text;
- nesting at most ``max_depth`` lists/mappings deep, checked before the data is built;
- integers that fit in 64 bits (``|x| < 2**63``), floats that are finite (no NaN, inf or
  ``1e999``);
- no YAML aliases (``*name``: with merge keys they expand exponentially);
- at most ``max_values`` values in all.

Callers turn the error into their module's own type (``FaultFileError``, ``ObjectSetError``).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal

__all__ = [
    "MAX_BYTES",
    "MAX_DEPTH",
    "MAX_VALUES",
    "ConfigFileError",
    "check_values",
    "load_data",
    "load_json_text",
    "load_yaml_text",
    "read_bytes",
    "read_text",
]

MAX_BYTES = 1 << 20  # 1 MiB: a hand-written configuration file is a few kB
MAX_DEPTH = 64
MAX_VALUES = 100_000
INT_LIMIT = 2**63  # integers must satisfy |x| < INT_LIMIT
_MAX_INT_DIGITS = 80  # longer digit strings are refused before int() (which caps at 4300)

# what the depth scan looks at: brackets, and quotes and backslashes to skip strings
_JSON_TOKENS = re.compile(r'[\[\]{}"\\]')
_LIST_ITEM = re.compile(r"(\[\d+\])+$")  # trailing list indices of a field path


class ConfigFileError(ValueError):
    """A configuration file that cannot be read safely; the message names the file (and the
    field, where known)."""


class _BigInt(str):
    """An integer literal too long to convert; reported with its field by `check_values`."""


def read_bytes(path: Path | str, max_bytes: int = MAX_BYTES, what: str = "file") -> bytes:
    """The bytes of the regular file ``path``, at most ``max_bytes`` of them.

    Parameters
    ----------
    path : Path or str
        The file to read.
    max_bytes : int
        Larger files are refused (read only that far, so a huge file costs nothing).
    what : str
        What the file is, for errors ("fault file").

    Returns
    -------
    bytes
        The file's content.

    Raises
    ------
    ConfigFileError
        For a missing path, a folder or other non-regular file, a read error or a file larger
        than ``max_bytes``.
    """
    path = Path(path)
    cannot = f"{path}: cannot read the {what}"
    if path.is_dir():
        raise ConfigFileError(f"{cannot}: it is a folder, not a file")
    if not path.exists():
        raise ConfigFileError(f"{cannot}: it does not exist")
    if not path.is_file():  # a FIFO would block, a device never end
        raise ConfigFileError(f"{cannot}: it is not a regular file")
    try:
        with path.open("rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise ConfigFileError(f"{cannot}: {exc.strerror or exc}") from None
    if len(data) > max_bytes:
        raise ConfigFileError(f"{cannot}: it is larger than {max_bytes} bytes")
    return data


def read_text(path: Path | str, max_bytes: int = MAX_BYTES, what: str = "file") -> str:
    """The UTF-8 text of the regular file ``path`` (`read_bytes`, then decoded).

    Raises
    ------
    ConfigFileError
        As `read_bytes`, and for a file that is not UTF-8.
    """
    data = read_bytes(path, max_bytes, what)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigFileError(f"{path}: is not UTF-8 text") from None


def _line(text: str, offset: int) -> int:
    return text.count("\n", 0, offset) + 1


def _check_json_depth(text: str, source: str, max_depth: int) -> None:
    """Refuse nesting deeper than ``max_depth`` with a linear scan, before ``json`` recurses."""
    depth, in_string, escaped = 0, False, -1
    for m in _JSON_TOKENS.finditer(text):  # linear: no backtracking over strings
        token, at = m.group(), m.start()
        if in_string:
            if at == escaped:
                continue
            if token == "\\":
                escaped = at + 1
            elif token == '"':
                in_string = False
        elif token == '"':
            in_string = True
        elif token in "[{":
            depth += 1
            if depth > max_depth:
                raise ConfigFileError(f"{source}: line {_line(text, at)}: nested deeper "
                                      f"than {max_depth} lists/objects")
        elif token in "]}":
            depth -= 1


def _json_int(literal: str) -> int | _BigInt:
    digits = len(literal.lstrip("-"))
    return _BigInt(literal) if digits > _MAX_INT_DIGITS else int(literal)


def _json_constant(name: str) -> float:
    return float(name)  # NaN, Infinity, -Infinity: refused by check_values with their field


def load_json_text(text: str, source: str, max_depth: int = MAX_DEPTH,
                   max_values: int = MAX_VALUES) -> Any:
    """Parse JSON text within the module's bounds.

    Parameters
    ----------
    text : str
        The JSON document.
    source : str
        Names the document in errors (usually its path).
    max_depth, max_values : int
        Bounds on nesting and on the number of values.

    Returns
    -------
    Any
        The parsed data (dicts, lists, str, int, float, bool, None).

    Raises
    ------
    ConfigFileError
        For invalid JSON or anything outside the bounds.
    """
    _check_json_depth(text, source, max_depth)
    try:
        data = json.loads(text, parse_int=_json_int, parse_constant=_json_constant)
    except json.JSONDecodeError as exc:
        raise ConfigFileError(f"{source}: is not valid JSON ({exc})") from None
    except RecursionError:  # the scan above makes this unreachable; kept as a last guard
        raise ConfigFileError(f"{source}: nested too deeply") from None
    check_values(data, source, max_values)
    return data


def _yaml_loader(source: str, max_depth: int) -> type:
    import yaml

    class BoundedLoader(yaml.SafeLoader):
        """SafeLoader with a nesting bound (its composer recurses once per level), no aliases,
        and long integers kept as text for `check_values` to report (``int()`` caps at 4300
        digits)."""

        _depth = 0

        def compose_node(self, parent: Any, index: Any) -> Any:
            event = self.peek_event()
            where = f"{source}: line {event.start_mark.line + 1}"
            # aliases (with merge keys) expand exponentially; configuration needs none
            if isinstance(event, yaml.AliasEvent):
                raise ConfigFileError(f"{where}: YAML aliases (*{event.anchor}) are not "
                                      "supported in configuration files")
            self._depth += 1
            try:
                if self._depth > max_depth:
                    raise ConfigFileError(f"{where}: nested deeper than {max_depth} "
                                          "lists/mappings")
                return super().compose_node(parent, index)
            finally:
                self._depth -= 1

        def construct_yaml_int(self, node: Any) -> Any:
            digits = re.sub(r"[^0-9a-fA-F]", "", str(node.value))
            if len(digits) > _MAX_INT_DIGITS:
                return _BigInt(node.value)
            return super().construct_yaml_int(node)

    BoundedLoader.add_constructor("tag:yaml.org,2002:int", BoundedLoader.construct_yaml_int)
    return BoundedLoader


def load_yaml_text(text: str, source: str, max_depth: int = MAX_DEPTH,
                   max_values: int = MAX_VALUES) -> Any:
    """Parse YAML text (safe tags only) within the module's bounds.

    Parameters
    ----------
    text : str
        The YAML document (one document).
    source : str
        Names the document in errors (usually its path).
    max_depth, max_values : int
        Bounds on nesting and on the number of values.

    Returns
    -------
    Any
        The parsed data.

    Raises
    ------
    ConfigFileError
        For invalid YAML or anything outside the bounds.
    """
    import yaml

    try:
        data = yaml.load(text, Loader=_yaml_loader(source, max_depth))  # noqa: S506 (safe)
    except yaml.YAMLError as exc:
        reason = " ".join(str(exc).split())
        raise ConfigFileError(f"{source}: is not valid YAML ({reason})") from None
    except ConfigFileError:
        raise
    except (ValueError, ArithmeticError, LookupError, TypeError, AttributeError) as exc:
        # PyYAML's constructors fail this way on some scalars: a timestamp out of range, an
        # empty tagged value ("!!int " is an IndexError)
        raise ConfigFileError(f"{source}: a value YAML cannot convert "
                              f"({type(exc).__name__}: {exc})") from None
    except RecursionError:  # the composer's bound makes this unreachable; a last guard
        raise ConfigFileError(f"{source}: nested too deeply") from None
    check_values(data, source, max_values)
    return data


def _walk(data: Any) -> Iterator[tuple[str, Any]]:
    """Every value with its field path (``faults[0].seed``), depth first, without recursion."""
    stack: list[tuple[str, Any]] = [("", data)]
    while stack:
        where, value = stack.pop()
        yield where, value
        if isinstance(value, dict):
            for k, v in reversed(value.items()):
                name = f"{where}.{k}" if where else str(k)
                stack += [(name, v), (f"{name} (key)", k)]
        elif isinstance(value, list):
            stack.extend((f"{where}[{i}]", v) for i, v in reversed(list(enumerate(value))))


def check_values(data: Any, source: str, max_values: int = MAX_VALUES) -> None:
    """Refuse numbers outside 64-bit integers or finite floats, and more than ``max_values``
    values in all.

    Parameters
    ----------
    data : Any
        Parsed JSON/YAML data (already bounded in depth).
    source : str
        Names the document in errors.
    max_values : int
        The most values accepted (keys included).

    Raises
    ------
    ConfigFileError
        Naming the first offending field.
    """
    for count, (where, value) in enumerate(_walk(data), start=1):
        if count > max_values:
            raise ConfigFileError(f"{source}: more than {max_values} values: not a "
                                  "configuration file")
        field = where or "the document"
        if isinstance(value, _BigInt):
            raise ConfigFileError(f"{source}: {field} is out of range: an integer of "
                                  f"{len(value)} characters")
        if isinstance(value, bool):
            continue
        if isinstance(value, int) and abs(value) >= INT_LIMIT:
            raise ConfigFileError(f"{source}: {field} is out of range: {value} (|x| < 2**63)")
        if isinstance(value, float) and not math.isfinite(value):
            # named by the list it is in ("human.box.center must be finite"), then exactly
            base = _LIST_ITEM.sub("", where) or "the document"
            at = f" at {where}" if where != base else ""
            raise ConfigFileError(f"{source}: {base} must be finite, got {value}{at}")


def load_data(path: Path | str, fmt: Literal["json", "yaml"] | None = None,
              max_bytes: int = MAX_BYTES, max_depth: int = MAX_DEPTH,
              max_values: int = MAX_VALUES, what: str = "file") -> Any:
    """Read and parse a JSON or YAML file within the module's bounds.

    Parameters
    ----------
    path : Path or str
        The file.
    fmt : "json", "yaml" or None
        The format; None: JSON for a ``.json`` suffix, else YAML.
    max_bytes, max_depth, max_values : int
        The bounds (module docstring).
    what : str
        What the file is, for errors ("fault file").

    Returns
    -------
    Any
        The parsed data.

    Raises
    ------
    ConfigFileError
        When the file cannot be read, does not parse, or is outside the bounds.
    """
    path = Path(path)
    text = read_text(path, max_bytes, what)
    if fmt is None:
        fmt = "json" if path.suffix.lower() == ".json" else "yaml"
    if fmt == "json":
        return load_json_text(text, str(path), max_depth, max_values)
    return load_yaml_text(text, str(path), max_depth, max_values)
