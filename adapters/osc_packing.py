"""OSC bytes built once, filled per frame: message templates and bundle heads.

python-osc encodes every address, type tag and timetag; a template keeps the bytes of a message
up to its trailing numeric arguments, so a frame only packs numbers behind it.
"""

from __future__ import annotations

import struct
from typing import Any

from pythonosc.osc_bundle_builder import OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder

__all__ = ["element_head", "bundle", "bundle_head", "ARG_BYTES", "pack_format"]

#: Bytes of each numeric OSC argument type.
ARG_BYTES = {"i": 4, "f": 4, "d": 8}
_SIZE = struct.Struct(">i")


def element_head(address: str, type_tags: str, leading: tuple[Any, ...] = ()) -> bytes:
    """Element size, address, type tags and ``leading`` arguments of a bundled message.

    ``type_tags`` covers every argument; those after the leading ones must be numeric, and the
    caller appends them packed with :func:`pack_format` of the remaining tags.
    """
    builder = OscMessageBuilder(address)
    for tag, value in zip(type_tags, leading):
        builder.add_arg(value, tag)
    numeric = type_tags[len(leading):]
    for tag in numeric:
        builder.add_arg(0 if tag == "i" else 0.0, tag)
    dgram = builder.build().dgram
    trailing = sum(ARG_BYTES[tag] for tag in numeric)
    return _SIZE.pack(len(dgram)) + dgram[:len(dgram) - trailing]


def pack_format(type_tags: str) -> struct.Struct:
    """The big-endian struct of numeric OSC arguments with these type tags."""
    return struct.Struct(">" + type_tags)


def bundle_head(timestamp: float) -> bytes:
    """'#bundle' and the NTP timetag of a Unix time, before the first element."""
    return OscBundleBuilder(timestamp).build().dgram


def bundle(timestamp: float, elements: list[bytes]) -> bytes:
    """One bundle of already framed elements (see :func:`element_head`)."""
    return bundle_head(timestamp) + b"".join(elements)
