"""What every command of the project (rig-autotune, python -m reports, python -m experiments...) shares
on its command line: bad input is one line on stderr and exit code 2, before anything is written."""

from __future__ import annotations

import argparse
import functools
import sys

STORAGE_VAR = "RIG_AUTOTUNE_STORAGE"
"""the environment variable that hands a storage URL (and its password) to the commands and their workers
instead of argv, where every user's `ps` would show it"""


class OneLineParser(argparse.ArgumentParser):
    """A parser whose errors are one line under the command's name, `rig-autotune: error: ...`, the prefix
    of every other error of the command: its subcommands' parsers say which they are in the hint."""

    def __init__(self, *args, command: str | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self.command = command or self.prog  # what errors start with: the top-level command's name

    def add_subparsers(self, **kwargs):
        kwargs.setdefault("parser_class", functools.partial(OneLineParser, command=self.command))
        return super().add_subparsers(**kwargs)

    def error(self, message: str):  # one line, not argparse's usage block
        fail(f"{message} (see {self.prog} --help)", prog=self.command)


def fail(message: str, code: int = 2, prog: str = "rig-autotune"):
    print(f"{prog}: error: {message}", file=sys.stderr)
    sys.exit(code)


def positive(text: str) -> int:
    """An argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def port(text: str) -> int:
    """An argparse type: a TCP port."""
    value = positive(text)
    if value > 65535:
        raise argparse.ArgumentTypeError(f"must be a TCP port, 1 to 65535, got {value}")
    return value


def comma_names(text: str) -> tuple[str, ...]:
    """An argparse type: comma-separated names, none empty."""
    found = tuple(name.strip() for name in text.split(","))
    if not all(found):
        raise argparse.ArgumentTypeError(f"comma-separated names, none empty, got {text!r}")
    return found
