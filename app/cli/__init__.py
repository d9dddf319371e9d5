"""The ``mrs`` command: ``serve``, ``worker``, ``migrate`` (the service, in service.py), ``solve``,
``study`` (the solver on a file, in solve.py), ``calibrate`` (calibrate.py), ``example``, ``import`` (problem
files, in data.py), ``submit`` and ``demo`` (clients of a running service, in client.py), ``plot`` (figures of a
result, plot.py) and ``keys`` (keys.py)."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Sequence

#: Every ``mrs`` process runs one solve at a time: single-threaded BLAS and OpenMP. Set by :func:`main`
#: before anything loads numpy; the workers that ``mrs serve`` starts inherit it (and run ``main`` too).
THREAD_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def add_method_argument(parser: argparse.ArgumentParser, required: bool = False, default: str | None = None,
                        help: str | None = None) -> None:
    """``--method``: one of the solver's methods."""
    from solver.model.settings import METHODS

    parser.add_argument("--method", choices=METHODS, default=default, required=required, metavar="METHOD",
                        help=help or f"one of {', '.join(METHODS)}")


def build_parser() -> argparse.ArgumentParser:
    """The parser of every ``mrs`` command (each sets ``func``, the function that runs it)."""
    from . import calibrate, client, data, keys, plot, service, solve

    parser = argparse.ArgumentParser(prog="mrs", description="Muscle redundancy solver and service.")
    sub = parser.add_subparsers(dest="command", required=True)
    service.register(sub)
    solve.register(sub)
    calibrate.register(sub)
    data.register(sub)
    client.register(sub)
    keys.register(sub)
    plot.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    os.environ.update(THREAD_ENV)  # before any command imports numpy
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:  # the reader went away (mrs ... | head): stop quietly, as a Unix tool does
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
