"""Real cells named in a rig: ``wamt serve`` fuses a tracker that sends our JSON over the network."""

from __future__ import annotations

import dataclasses
import socket
import subprocess
import sys
import time

import numpy as np
from oscpeer import free_udp_port

from frames import as_array, decode, make_frame, reassemble
from wamt.adapters.udp_json import encode_frame

RIG = """
[rig]
name = "one-tracker"
master = "tracker"

[[cell]]
name = "tracker"
source = "network"
address = "127.0.0.1:{port}"
[cell.placement]
position = [1.0, 0.0, 0.0]
"""


def test_serve_fuses_a_network_fed_tracker_named_in_the_rig(tmp_path):
    in_port, out_port = free_udp_port(), free_udp_port()
    rig = tmp_path / "rig.toml"
    rig.write_text(RIG.format(port=in_port))
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", out_port))
    receiver.setblocking(False)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    proc = subprocess.Popen(
        [sys.executable, "-m", "wamt.cli", "serve", "--config", str(rig), "--duration", "4",
         "--adapter", f"udp-json:port={out_port}"],
        stderr=subprocess.PIPE, text=True,
    )
    pose = make_frame(1, seed=3, cell="tracker", all_tracked=True)
    docs = []
    try:
        deadline = time.monotonic() + 8.0
        sequence = 0
        while time.monotonic() < deadline and proc.poll() is None:
            sequence += 1
            frame = dataclasses.replace(pose, timestamp=time.time(), sequence=sequence)
            for datagram in encode_frame(frame):
                sender.sendto(datagram, ("127.0.0.1", in_port))
            try:
                while True:
                    docs.append(decode(receiver.recv(65536)))
            except BlockingIOError:
                pass
            time.sleep(1 / 30)  # the tracker's frame rate
        _, stderr = proc.communicate(timeout=20)
    finally:
        proc.kill()
        sender.close()
        receiver.close()
    assert proc.returncode == 0, stderr
    people = [next(iter(f["people"].values())) for f in reassemble(docs).values() if f["people"]]
    assert len(people) > 20
    got = as_array(people[-1]["position"], 3)
    # The cell stands 1 m along +X in the world: the fused person is the sent one, moved by that.
    np.testing.assert_allclose(got, pose.positions[0] + [1.0, 0.0, 0.0], atol=0.01)
