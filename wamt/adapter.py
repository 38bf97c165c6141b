"""The output-adapter plug-in contract and its loader (entry-point group ``wamt.adapters``).

An adapter is a class with a tuple of :class:`Option` declarations and three methods. It is built
from keyword options, opened once (inside the running asyncio event loop, so a server adapter may
start listening on it), given every fused frame, and closed. ``send`` must never block: a slow or
absent receiver must cost the fusion nothing.

Every adapter also accepts the generic options of :data:`COMMON_OPTIONS` (``rate``), applied by
:func:`create_adapter` around the adapter, so no adapter implements them itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, Callable, ClassVar, Protocol, runtime_checkable

from .errors import AdapterError
from .pose import Frame

__all__ = [
    "Adapter", "Option", "AdapterSpec", "parse_adapter_spec", "available_adapters", "create_adapter",
    "COMMON_OPTIONS", "RateLimited", "non_negative_rate",
]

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


def non_negative_rate(text: str) -> float:
    """Option type: a finite frame rate >= 0 in frames per second (0: no limit)."""
    value = float(text)
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{text!r} is not a finite number >= 0")
    return value


#: Options every adapter accepts, implemented here once.
COMMON_OPTIONS: tuple[Option, ...] = (
    Option("rate", non_negative_rate, 0.0, "most frames per second to send; 0: every fused frame"),
)


class RateLimited:
    """Passes at most ``rate_hz`` frames per second of frame time to ``inner``, dropping the others.

    Frames are kept on a fixed grid of frame times, so 30 Hz limited to 10 Hz sends every third
    frame, and a pause (nobody merging) restarts the grid at the next frame.
    """

    options: ClassVar[tuple[Option, ...]] = ()

    def __init__(self, inner: Adapter, rate_hz: float) -> None:
        if not rate_hz > 0:
            raise AdapterError(f"rate={rate_hz}: a rate limit must be > 0 frames per second")
        self.inner = inner
        self.period_s = 1.0 / rate_hz
        self.skipped = 0
        self._next_s = -math.inf

    def open(self) -> None:
        self.inner.open()

    def send(self, frame: Frame) -> None:
        # A little slack so that 30 Hz frames are not lost to rounding when limited to 15 Hz.
        if frame.timestamp < self._next_s - 1e-3 * self.period_s:
            self.skipped += 1
            return
        late = frame.timestamp >= self._next_s + self.period_s
        self._next_s = (frame.timestamp if late else self._next_s) + self.period_s
        self.inner.send(frame)

    def close(self) -> None:
        self.inner.close()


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
    own = {opt.name: opt for opt in cls.options}
    common = {opt.name: opt for opt in COMMON_OPTIONS if opt.name not in own}
    declared = {**own, **common}
    kwargs: dict[str, Any] = {opt.name: opt.default for opt in common.values()}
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
    rate_hz = kwargs.pop("rate", 0.0) if "rate" in common else 0.0
    adapter = cls(**kwargs)
    return RateLimited(adapter, rate_hz) if rate_hz > 0 else adapter
