"""``wamt adapters``: list the installed output adapters and their options."""

from __future__ import annotations

import argparse

from ..adapter import COMMON_OPTIONS, Option, available_adapters

__all__ = ["add_parser", "run"]


def add_parser(verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    return verbs.add_parser(
        "adapters",
        help="list the installed output adapters and their options",
        description="List every adapter found in the entry-point group 'wamt.adapters', with its "
        "options and their defaults, as used by 'wamt serve --adapter NAME:KEY=VALUE,...'. "
        "Options listed under 'every adapter' apply to all of them.",
    )


def _option_line(opt: Option) -> str:
    return f"    {opt.name + '=' + str(opt.default):<24} {opt.help}"


def run(args: argparse.Namespace) -> int:
    for name, cls in sorted(available_adapters().items()):
        doc = (cls.__doc__ or "").strip().splitlines()
        print(f"{name}: {doc[0] if doc else ''}")
        for opt in cls.options:
            print(_option_line(opt))
    print("every adapter:")
    for opt in COMMON_OPTIONS:
        print(_option_line(opt))
    return 0
