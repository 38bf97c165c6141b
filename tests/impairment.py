"""A lossy, slow network link between test namespaces, made in user space from pairs of TUN devices.

Kernels without the netem queueing discipline (many VMs and containers) cannot delay or drop packets
on a veth pair, so the test hosts are joined by point-to-point TUN devices instead, and this relay
carries every IP packet from one device of a pair to the other after a random delay, dropping some:
TCP above it sees real delay, jitter, loss and retransmissions.

Run as ``python impairment.py --seconds S --delay-ms D --jitter-ms J --loss P A1 B1 [A2 B2 ...]`` with
the devices still in the caller's namespace (``ip tuntap add dev A1 mode tun``); it prints ``ready`` once
it holds them all, after which they may be moved into their namespaces. It stops after ``S`` seconds or
once every pair has gone (a device is deleted with its namespace), and prints what it carried on stderr.
"""

from __future__ import annotations

import argparse
import errno
import fcntl
import heapq
import os
import random
import select
import struct
import sys
import time

_TUNSETIFF = 0x400454CA
_IFF_TUN = 0x0001
_IFF_NO_PI = 0x1000
# A device that vanished with its namespace answers with one of these; one that is down (not yet
# configured, or its namespace being torn down) refuses writes with EIO: the packet is lost, as on a wire.
_GONE = (errno.EBADFD, errno.ENODEV)
_DOWN = (errno.EIO, errno.ENXIO)


def open_tun(name: str) -> int:
    """A non-blocking descriptor of the existing TUN device ``name`` (IP packets, no extra header)."""
    fd = os.open("/dev/net/tun", os.O_RDWR | os.O_NONBLOCK)
    fcntl.ioctl(fd, _TUNSETIFF, struct.pack("16sH", name.encode(), _IFF_TUN | _IFF_NO_PI))
    return fd


def relay(pairs: list[tuple[int, int]], seconds: float, delay_s: float, jitter_s: float, loss: float,
          seed: int = 1) -> dict[str, int]:
    """Carry packets both ways within each pair of descriptors until ``seconds`` pass or all are gone."""
    rng = random.Random(seed)
    peer = {a: b for a, b in pairs} | {b: a for a, b in pairs}
    alive = set(peer)
    due: list[tuple[float, int, int, bytes]] = []
    counts = {"carried": 0, "dropped": 0}
    order = 0
    end = time.monotonic() + seconds
    while alive and time.monotonic() < end:
        wait = 0.05 if not due else min(0.05, max(0.0, due[0][0] - time.monotonic()))
        readable, _, _ = select.select(list(alive), [], [], wait)
        now = time.monotonic()
        for fd in readable:
            for _ in range(256):  # bounded: a flood cannot starve the sending side
                try:
                    packet = os.read(fd, 65536)
                except BlockingIOError:
                    break
                except OSError as err:
                    if err.errno not in _GONE + _DOWN:
                        raise
                    if err.errno in _GONE:
                        alive.discard(fd)
                    break
                if rng.random() < loss:
                    counts["dropped"] += 1
                    continue
                order += 1
                heapq.heappush(due, (now + max(0.0, rng.gauss(delay_s, jitter_s)), order, peer[fd], packet))
        while due and due[0][0] <= time.monotonic():
            _, _, fd, packet = heapq.heappop(due)
            if fd not in alive:
                continue
            try:
                os.write(fd, packet)
                counts["carried"] += 1
            except OSError as err:
                if err.errno in _GONE:
                    alive.discard(fd)
                elif err.errno in _DOWN:
                    counts["dropped"] += 1
                else:
                    raise
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, required=True)
    parser.add_argument("--delay-ms", type=float, default=5.0)
    parser.add_argument("--jitter-ms", type=float, default=1.0)
    parser.add_argument("--loss", type=float, default=0.01)
    parser.add_argument("devices", nargs="+")
    args = parser.parse_args()
    if len(args.devices) % 2:
        parser.error("devices come in pairs")
    fds = [open_tun(name) for name in args.devices]
    print("ready", flush=True)
    counts = relay(list(zip(fds[::2], fds[1::2])), args.seconds, args.delay_ms / 1000, args.jitter_ms / 1000,
                   args.loss)
    print(f"impairment: carried {counts['carried']} packets, dropped {counts['dropped']}", file=sys.stderr)


if __name__ == "__main__":
    main()
