"""A depth sensor as a cell through OpenNI 2 and NiTE 2 (the extra ``wamt[openni]``).

OpenNI 2 opens the device (by URI, or the first one found); NiTE 2's user tracker turns its depth
into skeletons, converted by :func:`wamt.sources.nite.nite_users_to_frame`. Whatever is missing
(the Python package, libOpenNI2, a device, the proprietary libNiTE2) is a SourceError naming it.
"""

from __future__ import annotations

import logging
import os
import platform
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import SourceError
from ..pose import Frame
from .nite import nite_users_to_frame

__all__ = ["OpenNIDevice", "NiteCell", "openni_directories"]

log = logging.getLogger("wamt.sources")

#: Milliseconds to wait for a frame before reporting the device as silent.
FRAME_TIMEOUT_MS = 2000


def openni_directories() -> list[str]:
    """Where libOpenNI2.so is looked for: $OPENNI2_REDIST64, $OPENNI2_REDIST, then the system's."""
    env = [os.environ[k] for k in ("OPENNI2_REDIST64", "OPENNI2_REDIST") if k in os.environ]
    system = [f"/usr/lib/{platform.machine()}-linux-gnu", "/usr/lib", "/usr/local/lib"]
    return [d for d in env + system if (Path(d) / "libOpenNI2.so").is_file()]


def _openni2() -> Any:
    try:
        from openni import openni2
    except ImportError as err:
        raise SourceError("the OpenNI 2 cell needs the openni package: pip install 'wamt[openni]'") from err
    return openni2


@dataclass
class OpenNIDevice:
    """An open OpenNI 2 device; ``uri`` None opens the first one found (``b"Dummy"`` is OpenNI's test device)."""

    uri: str | None = None
    directories: list[str] | None = None
    device: Any = field(init=False, default=None)

    def open(self) -> OpenNIDevice:
        openni2 = _openni2()
        dirs = self.directories if self.directories is not None else openni_directories()
        if not dirs:
            raise SourceError("libOpenNI2.so not found: install OpenNI 2 (Debian: apt-get install "
                              "libopenni2-dev) or set OPENNI2_REDIST64 to its folder")
        try:
            openni2.initialize(dirs)
        except Exception as err:  # the bindings raise their own InitializationError
            raise SourceError(f"OpenNI 2 does not start from {', '.join(dirs)}: {err}") from err
        try:
            self.device = openni2.Device.open_any() if self.uri is None else openni2.Device(self.uri.encode())
        except Exception as err:  # the bindings raise their own OpenNIError
            what = "any device" if self.uri is None else f"device {self.uri!r}"
            raise SourceError(f"OpenNI 2 cannot open {what}: {err}; is the sensor plugged in?") from err
        return self

    @property
    def uri_opened(self) -> str:
        return self.device.get_device_info().uri.decode()

    def depth_frames(self, count: int) -> list[tuple[int, int, int]]:
        """Read ``count`` depth frames: (frame index, width, height); SourceError on a silent device."""
        openni2 = _openni2()
        stream = self.device.create_depth_stream()
        stream.start()
        try:
            out = []
            for _ in range(count):
                if openni2.wait_for_any_stream([stream], timeout=FRAME_TIMEOUT_MS / 1000) is None:
                    silent = f"no depth frame in {FRAME_TIMEOUT_MS} ms"
                    raise SourceError(f"OpenNI 2 device {self.uri_opened}: {silent}")
                frame = stream.read_frame()
                out.append((frame.frameIndex, frame.width, frame.height))
            return out
        finally:
            stream.stop()
            stream.close()

    def close(self) -> None:
        if self.device is not None:
            self.device.close()
            self.device = None


@dataclass
class NiteCell:
    """A polled cell running NiTE 2's user tracker on an OpenNI 2 device."""

    name: str
    device: OpenNIDevice
    rate_hz: float = 30.0
    nite_directories: list[str] | None = None
    _tracker: Any = field(init=False, default=None)
    _sequence: int = 0

    def open(self) -> NiteCell:
        from openni import nite2

        dirs = self.nite_directories or [os.environ.get("NITE2_REDIST64", os.environ.get("NITE2_REDIST", "."))]
        try:
            nite2.initialize(dirs)
        except Exception as err:  # InitializationError when libNiTE2.so is absent
            raise SourceError(
                f"NiTE 2 (libNiTE2.so) not found in {', '.join(dirs)}: NiTE 2 is proprietary and not packaged; "
                "install its redistributable and set NITE2_REDIST64 to the folder holding libNiTE2.so"
            ) from err
        self._tracker = nite2.UserTracker(self.device.device)
        return self

    def read(self, now: float) -> Frame | None:
        self._sequence += 1
        try:
            nite_frame = self._tracker.read_frame()
        except Exception as err:  # NiteError when the device is unplugged
            raise SourceError(f"NiTE 2 cell {self.name}: cannot read a frame: {err}") from err
        result = nite_users_to_frame(self.name, now, self._sequence, nite_frame.users)
        for user in result.appeared:
            log.info("cell %s: user %d appeared", self.name, user)
            self._tracker.start_skeleton_tracking(user)
        for user in result.lost:
            log.info("cell %s: user %d left", self.name, user)
        return result.frame
