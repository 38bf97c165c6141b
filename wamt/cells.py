"""The cells of a rig that are not simulated: real sensors, serial devices and trackers on the network."""

from __future__ import annotations

from .rig import CellConfig, Rig
from .runner import Cell, PushCell

__all__ = ["real_cells"]


def real_cells(rig: Rig, rate_hz: float) -> tuple[list[Cell], list[PushCell]]:
    """Polled and push cells for every cell of ``rig`` whose source is not ``simulated``.

    Hardware libraries are imported only for the sources a rig names, so a rig without them runs
    where they are not installed.
    """
    polled: list[Cell] = []
    pushed: list[PushCell] = []
    for config in rig.cells:
        if config.source == "network":
            pushed.append(_network(config))
        elif config.source == "serial":
            polled.append(_serial(config, rate_hz))
        elif config.source == "openni":
            polled.append(_openni(config, rate_hz))
    return polled, pushed


def _network(config: CellConfig) -> PushCell:
    from .sources.network import NetworkCell

    host, _, port = str(config.address).rpartition(":")
    return NetworkCell(config.name, host, int(port))


def _serial(config: CellConfig, rate_hz: float) -> Cell:
    from .sources.serial import SerialCell

    return SerialCell(config.name, str(config.address), rate_hz=rate_hz)


def _openni(config: CellConfig, rate_hz: float) -> Cell:
    from .sources.openni import NiteCell, OpenNIDevice

    return NiteCell(config.name, OpenNIDevice(config.address).open(), rate_hz=rate_hz).open()
