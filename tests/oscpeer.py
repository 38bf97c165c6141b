"""liblo's oscdump as a test peer: an OSC implementation independent of ours, read line by line."""

from __future__ import annotations

import queue
import socket
import subprocess
import threading
import time
from dataclasses import dataclass

import pytest

from wamt.adapters.osc import OscAdapter
from wamt.pose import Frame

__all__ = ["Line", "OscDump", "free_udp_port", "send_and_read", "NTP_UNIX_OFFSET", "WAIT_S"]

NTP_UNIX_OFFSET = 2_208_988_800
WAIT_S = 5.0




@dataclass
class Line:
    """One message as oscdump prints it: '<ntp hex sec>.<hex frac> <address> <types> <args...>'."""

    unix_time: float
    address: str
    types: str
    args: list  # floats, and str for string arguments (which oscdump prints in quotes)

    @classmethod
    def parse(cls, text: str) -> Line:
        stamp, address, types, *args = text.split()
        seconds, fraction = (int(part, 16) for part in stamp.split("."))
        values = [a.strip('"') if a.startswith('"') else float(a) for a in args]
        return cls(seconds - NTP_UNIX_OFFSET + fraction / 2**32, address, types, values)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class OscDump:
    """oscdump on a free port, its stdout read by a thread so every wait has a deadline."""

    def __init__(self, path: str) -> None:
        self.port = free_udp_port()
        self._proc = subprocess.Popen(
            [path, "-L", str(self.port)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
        )
        self._lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()
        self._wait_until_listening()

    def _read(self) -> None:
        assert self._proc.stdout is not None
        for text in self._proc.stdout:
            self._lines.put(text.strip())

    def _wait_until_listening(self) -> None:
        # oscdump prints nothing when ready; probe until one probe comes back.
        probe = b"/probe\x00\x00,\x00\x00\x00"
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            for _ in range(int(WAIT_S / 0.1)):
                sock.sendto(probe, ("127.0.0.1", self.port))
                try:
                    self._lines.get(timeout=0.1)
                    return
                except queue.Empty:
                    assert self._proc.poll() is None, "oscdump exited"
        pytest.fail(f"oscdump did not start listening on port {self.port} within {WAIT_S} s")

    def messages(self, count: int) -> list[Line]:
        """The next ``count`` /wamt messages, failing if they do not all arrive in time."""
        deadline = time.monotonic() + WAIT_S
        found: list[Line] = []
        while len(found) < count:
            try:
                text = self._lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                pytest.fail(f"oscdump printed {len(found)} of {count} messages within {WAIT_S} s")
            if text.split()[1:2] != ["/probe"]:
                found.append(Line.parse(text))
        return found

    def close(self) -> None:
        self._proc.terminate()
        self._proc.wait(timeout=WAIT_S)


def send_and_read(frame: Frame, dump: OscDump, count: int, **options) -> list[Line]:
    """Send one frame with an osc adapter to ``dump`` and read back the next ``count`` messages."""
    adapter = OscAdapter(port=dump.port, **options)
    adapter.open()
    try:
        adapter.send(frame)
    finally:
        adapter.close()
    return dump.messages(count)
