"""Errors a user can act on. The rfdnet commands and the benchmark scripts (`run_script`) print them
as one line and exit with code 2."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Callable


class InputError(ValueError):
    """Bad input from the user: a missing or malformed file, an invalid argument, a refused overwrite."""


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message (its class name when it has none), for one-line errors."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else exc.__class__.__name__


class ArgumentParser(argparse.ArgumentParser):
    """argparse's parser with a bad flag worded as one line, not argparse's usage block."""

    def error(self, message: str) -> None:
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def run_script(main: Callable[[], object]) -> None:
    """Run a script's `main` as the rfdnet commands run theirs: an InputError prints one line,
    `SCRIPT: error: ...` as argparse words its own, and exits with code 2 instead of a traceback."""
    try:
        main()
    except InputError as exc:
        print(f"{Path(sys.argv[0]).name}: error: {exc}", file=sys.stderr)
        sys.exit(2)
