"""``wamt keys``: make the CURVE key pairs that authenticate and encrypt the links of a node tree."""

from __future__ import annotations

import argparse
import logging
import re
from pathlib import Path

import zmq.auth

from ..errors import ConfigError

log = logging.getLogger("wamt")

_NAME = re.compile(r"[A-Za-z0-9_-]+")


def add_parser(verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    keys = verbs.add_parser(
        "keys",
        help="make CURVE key pairs for the nodes of a node tree",
        description="Write NAME.key (public: copy it to the parent and children of NAME) and "
        "NAME.key_secret (secret: keep it on NAME's machine only) for each node NAME into DIR.",
        epilog="example: wamt keys --dir keys root hall foyer",
    )
    keys.add_argument("names", nargs="+", metavar="NAME", help="node names, as in the [[node]] tables")
    keys.add_argument("--dir", type=Path, default=Path("keys"), help="directory for the key files (default keys)")
    return keys


def run(args: argparse.Namespace) -> int:
    for name in args.names:
        if not _NAME.fullmatch(name):
            raise ConfigError(f"invalid node name {name!r}; expected letters, digits, '_' or '-' only")
        for existing in (args.dir / f"{name}.key", args.dir / f"{name}.key_secret"):
            if existing.exists():
                raise ConfigError(f"{existing}: already exists; remove it first to make a new key for {name}")
    args.dir.mkdir(parents=True, exist_ok=True)
    for name in args.names:
        public, secret = zmq.auth.create_certificates(args.dir, name)
        Path(secret).chmod(0o600)
        log.info("node %s: public key %s, secret key %s", name, public, secret)
    return 0
