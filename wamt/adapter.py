"""The output-adapter plug-in contract and its loader (entry-point group ``wamt.adapters``).

An adapter is a class with a tuple of :class:`Option` declarations and three methods. It is built
from keyword options, opened once (inside the running asyncio event loop, so a server adapter may
start listening on it), given every fused frame, and closed. ``send`` must never block: a slow or
absent receiver must cost the fusion nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, Callable, ClassVar, Protocol, runtime_checkable

from .errors import AdapterError
from .pose import Frame

__all__ = ["Adapter", "Option", "AdapterSpec", "parse_adapter_spec", "available_adapters", "create_adapter"]

GROUP = "wamt.adapters"


@dataclass(frozen=True)
class Option:
    """One ``KEY=VALUE`` setting an adapter accepts."""

    name: str
    type: Callable[[str], Any]
    default: Any
    help: str


@runtime_checkable
class Adapter(Protocol):
    options: ClassVar[tuple[Option, ...]]

    def open(self) -> None: ...

    def send(self, frame: Frame) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class AdapterSpec:
    """An adapter name with its raw option strings, as given on the command line."""

    name: str
    options: dict[str, str]


def parse_adapter_spec(text: str) -> AdapterSpec:
    """Parse ``NAME[:KEY=VALUE,...]``."""
    name, _, rest = text.partition(":")
    name = name.strip()
    if not name:
        raise AdapterError(f"adapter spec {text!r}: expected NAME[:KEY=VALUE,...]")
    options: dict[str, str] = {}
    for item in filter(None, (part.strip() for part in rest.split(","))):
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise AdapterError(f"adapter spec {text!r}: option {item!r} is not KEY=VALUE")
        options[key.strip()] = value.strip()
    return AdapterSpec(name, options)


def available_adapters() -> dict[str, type]:
    """Every installed adapter class by name."""
    found: dict[str, type] = {}
    for ep in entry_points(group=GROUP):
        try:
            found[ep.name] = ep.load()
        except Exception as err:  # a broken third-party plug-in must not hide the others
            raise AdapterError(f"adapter {ep.name!r} ({ep.value}) failed to load: {err}") from err
    return found


def create_adapter(spec: AdapterSpec) -> Adapter:
    """Build an adapter from its spec, converting and checking every option."""
    adapters = available_adapters()
    if spec.name not in adapters:
        known = ", ".join(sorted(adapters)) or "none"
        raise AdapterError(f"unknown adapter {spec.name!r}; installed adapters: {known}")
    cls = adapters[spec.name]
    declared = {opt.name: opt for opt in cls.options}
    kwargs: dict[str, Any] = {}
    for key, raw in spec.options.items():
        if key not in declared:
            raise AdapterError(
                f"adapter {spec.name!r}: unknown option {key!r}; options are: {', '.join(declared)}"
            )
        opt = declared[key]
        try:
            kwargs[key] = opt.type(raw)
        except ValueError as err:
            raise AdapterError(
                f"adapter {spec.name!r}: option {key}={raw!r}: expected {opt.type.__name__} ({opt.help})"
            ) from err
    return cls(**kwargs)
