"""``wamt adapters``: list the installed output adapters and their options."""

from __future__ import annotations

import argparse

from ..adapter import available_adapters


def add_parser(verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    return verbs.add_parser(
        "adapters",
        help="list the installed output adapters and their options",
        description="List every adapter found in the entry-point group 'wamt.adapters', with its "
        "options and their defaults, as used by 'wamt serve --adapter NAME:KEY=VALUE,...'.",
    )


def run(args: argparse.Namespace) -> int:
    for name, cls in sorted(available_adapters().items()):
        doc = (cls.__doc__ or "").strip().splitlines()
        print(f"{name}: {doc[0] if doc else ''}")
        for opt in cls.options:
            print(f"    {opt.name}={opt.default!s:<12} {opt.help}")
    return 0
