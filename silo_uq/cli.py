"""The ``silo-uq`` command line: uncertainty quantification of silo discharge.

Every command writes only under its ``--out`` directory, atomically; bad input
gets one line on stderr and exit code 2, with nothing written.
"""
from __future__ import annotations

import argparse
import sys

from silo_uq.uq.curves import DataError
from silo_uq.uq.priors import PriorsError
from silo_uq.uq.study import StudyError
from silo_uq.uq.wpd import WPDError

from . import __version__
from .commands import bench, calibrate, compare, data, predict, propagate, simulate, sobol, study, surge
from .common import UsageError
from .files import OutError, check_out


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage too)
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="silo-uq", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"silo-uq {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for command in (simulate, bench, data, sobol, calibrate, propagate, study, surge, compare, predict):
        command.add(sub)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """A warning of a stage as one line on stderr: ``silo-uq: note: ...`` or ``silo-uq: warning: ...``."""
    from .workflow import Note

    kind = "note" if issubclass(category, Note) else "warning"
    print(f"silo-uq: {kind}: {message}", file=sys.stderr, flush=True)


def main(argv=None) -> int:
    import os
    import warnings

    os.environ.setdefault("MPLBACKEND", "Agg")  # files only, here and in the workers (a library import sets none)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if getattr(args, "out", None) is not None:  # before any work: nothing computed, nothing touched
            check_out(args.out)
        with warnings.catch_warnings():  # restores warnings.showwarning after the run
            warnings.showwarning = _show_warning
            args.run(args)
    except (UsageError, DataError, PriorsError, WPDError, StudyError, OutError) as exc:
        print(f"silo-uq: error: {exc}", file=sys.stderr)
        return 2
    return 0
