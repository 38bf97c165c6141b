"""Checking TOML configuration once, at the boundary, with errors that name file, key and expectation.

Every config reader (rigs, scenarios, node trees, merge settings) uses these, so that all of them
report problems the same way: ``rig.toml: cell[2].placement.position: expected 3 numbers ...``.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import ConfigError

__all__ = [
    "Key", "read_toml", "describe", "table", "tables", "required", "string", "choice", "number",
    "integer", "boolean", "vector", "vector3", "check_unique", "any_number",
]

_TOML_TYPES = {bool: "boolean", int: "integer", float: "float", str: "string", list: "array", dict: "table"}


@dataclass(frozen=True)
class Key:
    """Where a value sits: the file and the dotted key, for error messages."""

    file: str
    path: str

    def __truediv__(self, name: str) -> Key:
        return Key(self.file, f"{self.path}.{name}" if self.path else name)

    def at(self, index: int) -> Key:
        return Key(self.file, f"{self.path}[{index}]")

    def error(self, problem: str) -> ConfigError:
        return ConfigError(f"{self.file}: {self.path}: {problem}")


def read_toml(path: Path, source: str) -> dict[str, Any]:
    """The parsed TOML file; unreadable files, bad UTF-8 and syntax errors name the file and line."""
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except OSError as err:
        raise ConfigError(f"{source}: cannot read file: {err.strerror or err}") from err
    except UnicodeDecodeError as err:
        raise ConfigError(f"{source}: not UTF-8 text ({err.reason} at byte {err.start})") from err
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        # tomllib's message ends with "(at line L, column C)".
        raise ConfigError(f"{source}: invalid TOML: {err}") from err


def check_unique(names: list[str], key: Key, what: str) -> None:
    for i, name in enumerate(names):
        if name in names[:i]:
            first = names.index(name)
            raise (key.at(i) / "name").error(
                f"duplicate {what} name {name!r} (also {key.path}[{first}]); expected unique names"
            )


def describe(value: Any) -> str:
    kind = _TOML_TYPES.get(type(value), type(value).__name__)
    # Spell booleans the TOML way, as the user wrote them.
    text = str(value).lower() if isinstance(value, bool) else repr(value)
    return f"{text} ({kind})"


def table(value: Any, key: Key, allowed: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise key.error(f"expected a table, got {describe(value)}")
    for name in value:
        if name not in allowed:
            raise (key / name).error(f"unknown key; expected one of {', '.join(allowed)}")
    return value


def tables(value: Any, key: Key, minimum: int) -> list[Any]:
    if value is None or (isinstance(value, list) and len(value) < minimum):
        raise key.error(f"expected at least {minimum} [[{key.path}]] table(s)")
    if not isinstance(value, list):
        raise key.error(f"expected an array of tables [[{key.path}]], got {describe(value)}")
    return value


def required(table: Mapping[str, Any], name: str, key: Key, expect: str) -> Any:
    if name not in table:
        raise key.error(f"missing required key; expected {expect}")
    return table[name]


def string(value: Any, key: Key) -> str:
    if not isinstance(value, str):
        raise key.error(f"expected a string, got {describe(value)}")
    return value


def choice(value: Any, key: Key, what: str, options: tuple[str, ...]) -> str:
    text = string(value, key)
    if text not in options:
        raise key.error(f"unknown {what} {text!r}; expected one of {', '.join(options)}")
    return text


def number(value: Any, key: Key, expect: str, ok: Callable[[float], bool]) -> float:
    # bool is an int subclass in Python, but `true` is not a number in a rig file.
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise key.error(f"expected {expect}, got {describe(value)}")
    # TOML integers may exceed a float's range; that counts as not finite.
    number = float(value) if isinstance(value, float) or abs(value) < 2**63 else math.inf
    if not math.isfinite(number) or not ok(number):
        raise key.error(f"expected {expect}, got {value!r}")
    return number


def integer(value: Any, key: Key, expect: str, ok: Callable[[int], bool]) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not ok(value):
        raise key.error(f"expected {expect}, got {describe(value)}")
    return value


def vector(value: Any, key: Key, length: int, expect: str) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != length:
        raise key.error(f"expected {length} numbers {expect}, got {describe(value)}")
    return tuple(number(v, key.at(i), f"a finite number ({expect})", any_number) for i, v in enumerate(value))


def vector3(value: Any, key: Key, expect: str) -> tuple[float, float, float]:
    x, y, z = vector(value, key, 3, expect)
    return (x, y, z)


def boolean(value: Any, key: Key) -> bool:
    if not isinstance(value, bool):
        raise key.error(f"expected true or false, got {describe(value)}")
    return value


def any_number(_: float) -> bool:
    """Accept every finite number."""
    return True
