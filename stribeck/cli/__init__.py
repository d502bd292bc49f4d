"""The ``stribeck`` command line, the composition root: the one package that wires core, server,
web and bench together. Every subcommand takes ``--json`` and then prints one JSON object on
stdout; errors are one line on stderr and exit status 2.

``parser`` builds the commands and their options; each command runs from a module of its topic
(``experiments``, ``recordings``, ``diagnosis``, ``sweeps``, ``serve``, ``instruments``)."""

from __future__ import annotations

import sys

from stribeck.cli.parser import INSTRUMENTS, build_parser
from stribeck.core.errors import StribeckError
from stribeck.core.numba_cache import use_numba_cache_dir

__all__ = ["INSTRUMENTS", "build_parser", "main"]


def main(argv: list[str] | None = None) -> int:
    use_numba_cache_dir()  # before any compiled module is imported
    args = build_parser().parse_args(argv)
    if getattr(args, "cycles", 1) is not None and getattr(args, "cycles", 1) < 1:
        print("stribeck: error: --cycles must be >= 1", file=sys.stderr)
        return 2
    try:
        args.fn(args)
    except StribeckError as exc:
        print(f"stribeck: error: {exc}", file=sys.stderr)
        return 2
    return 0
