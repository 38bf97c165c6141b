"""A cell fed over the network: any tracker that sends our UDP JSON documents or OSC bundles.

Each datagram is told apart by its first byte (``{`` JSON, ``#`` an OSC bundle), parsed at the
boundary and put together into frames. Oversized, malformed or excess datagrams are dropped and
counted by reason; the cell never stops for bad input.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from dataclasses import dataclass, field

from ..errors import FrameError
from ..pose import Frame
from .drops import Drops
from .json_input import MAX_DOCUMENT_BYTES, decode_json_piece
from .osc_input import MAX_BUNDLE_BYTES, decode_osc_piece
from .pieces import FramePiece, Reassembler

__all__ = ["NetworkCell", "DEFAULT_PORT", "MAX_DATAGRAMS_PER_S"]

DEFAULT_PORT = 7100
#: Datagrams beyond this rate (with a burst of one second's worth) are dropped as "rate".
MAX_DATAGRAMS_PER_S = 2000.0


@dataclass
class _Bucket:
    """A token bucket: at most ``rate`` per second on average, ``rate`` at once."""

    rate: float
    _tokens: float = math.nan
    _last: float = 0.0

    def take(self, now: float) -> bool:
        if math.isnan(self._tokens):
            self._tokens, self._last = self.rate, now
        self._tokens = min(self.rate, self._tokens + (now - self._last) * self.rate)
        self._last = now
        if self._tokens < 1.0:
            return False
        self._tokens -= 1.0
        return True


def decode_piece(data: bytes) -> FramePiece:
    """A datagram in either of our formats -> its piece of a frame; FrameError otherwise."""
    if data[:1] == b"{":
        return decode_json_piece(data)
    if data[:8] == b"#bundle\x00":
        return decode_osc_piece(data)
    raise FrameError("neither a JSON document nor an OSC bundle")


@dataclass
class NetworkCell:
    """A push cell listening on UDP ``host:port`` (127.0.0.1 by default; port 0 picks a free one)."""

    name: str
    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    max_datagrams_per_s: float = MAX_DATAGRAMS_PER_S
    drops: Drops = field(init=False)
    frames: int = 0
    address: tuple[str, int] | None = None
    ready: asyncio.Event = field(init=False, default_factory=asyncio.Event)

    def __post_init__(self) -> None:
        self.drops = Drops(f"network cell {self.name}")
        self._pieces = Reassembler(self.name)
        self._bucket = _Bucket(self.max_datagrams_per_s)

    async def stream(self, submit: Callable[[Frame], None]) -> None:
        """Receive until cancelled, calling ``submit`` with every complete frame."""
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _Receiver(self, submit), local_addr=(self.host, self.port)
        )
        try:
            self.address = transport.get_extra_info("sockname")[:2]
            self.ready.set()
            await asyncio.Future()
        finally:
            transport.close()

    def receive(self, data: bytes, now: float) -> Frame | None:
        """One datagram in; the frame it completes, if any."""
        if not self._bucket.take(now):
            self.drops.count("rate", f"more than {self.max_datagrams_per_s:.0f} datagrams/s")
            return None
        limit = MAX_DOCUMENT_BYTES if data[:1] == b"{" else MAX_BUNDLE_BYTES
        if len(data) > limit:
            self.drops.count("oversized", f"{len(data)} bytes, more than {limit}")
            return None
        late, abandoned = self._pieces.late, self._pieces.abandoned
        try:
            frame = self._pieces.add(decode_piece(data))
        except FrameError as err:
            self.drops.count("malformed", str(err))
            return None
        if self._pieces.late > late:
            self.drops.count("late", "a piece of a frame older than one already delivered")
        if self._pieces.abandoned > abandoned:
            self.drops.count("incomplete", "a frame whose pieces did not all arrive",
                             self._pieces.abandoned - abandoned)
        if frame is not None:
            self.frames += 1
        return frame


class _Receiver(asyncio.DatagramProtocol):
    def __init__(self, cell: NetworkCell, submit: Callable[[Frame], None]) -> None:
        self._cell = cell
        self._submit = submit

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        frame = self._cell.receive(data, asyncio.get_running_loop().time())
        if frame is not None:
            self._submit(frame)
