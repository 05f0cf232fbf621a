"""``hbim-symmetry``: the command line, one module per command (analyze, serve, submit,
compare, templates, synth and demo).

Exit status: 0 success; 2 bad input or a cloud that is not a polygonal tower (one-line
reason on stderr); 1 internal error. The analysis and export options of ``analyze`` and
``submit`` are generated from the parameter table (:mod:`service.cli.options`) and checked
by its one validation, so they answer as the API does. Each command imports its heavy
modules (the pipeline, the exporters, the server) when it runs: ``--help`` starts without
them.
"""

from __future__ import annotations

import argparse
import atexit
import logging
import os
import sys

from analysis.core.heap import flush_stdio, limit_arenas
from analysis.errors import HBIMError
from analysis.version import __version__
from service.cli import analyze, compare, serve, submit, synth, templates

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT = 0, 1, 2
COMMANDS = (analyze, serve, submit, compare, templates, synth)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hbim-symmetry", description="Symmetry parameters of polygonal towers from point clouds."
    )
    p.add_argument("--version", action="version", version=f"hbim-symmetry {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="log what the pipeline does")
    sub = p.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.add(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )
    try:
        return args.func(args)
    except HBIMError as exc:
        print(f"hbim-symmetry: error: {exc.message}", file=sys.stderr)
        return EXIT_INPUT
    except (FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        print(f"hbim-symmetry: error: {exc.strerror}: {exc.filename}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        return 130
    except Exception as exc:  # an internal error: say so, keep the trace for -v
        if args.verbose:
            raise
        print(
            f"hbim-symmetry: internal error ({type(exc).__name__}: {exc}); rerun with -v and report it.",
            file=sys.stderr,
        )
        return EXIT_INTERNAL


def entry() -> None:
    """The ``hbim-symmetry`` command: the C heap's arena cap (before any thread starts:
    analysis.core.heap; ``serve`` sets the API's own), :func:`main`, its exit handlers
    (``atexit``: logging's flush, finalizers of temporary folders), the output buffers, Python's
    and the C library's; then the process ends without the interpreter's finalization. Freeing
    every module and object one by one (numba's and LLVM's, pxr's, ifcopenshell's,
    matplotlib's) took 0.45-0.55 s after an analysis, 8 % of a 10M-point run; every file is
    closed by then (the writers use ``with``, the libraries close their own). Threads are not
    joined: the commands leave none running (the passes' pool, :mod:`analysis.core.jit`, is idle
    between passes). ``analyze`` may settle the garbage collector in this process only
    (:data:`service.cli.analyze.OWN_PROCESS`). Tests call :func:`main`, which returns and changes
    nothing of the process."""
    limit_arenas()
    analyze.OWN_PROCESS = True
    code = main()
    atexit._run_exitfuncs()  # what a normal exit runs first (the private name is the only way to ask)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (| head) or stream: nothing left to say there
            pass
    flush_stdio()
    os._exit(0 if code is None else int(code))


if __name__ == "__main__":
    entry()
