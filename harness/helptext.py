"""The commands' --help, written once: an option that sets a config field takes its help from the docstring under
that field (as CleanRL's Args does through tyro), and --profile's is the same in every command."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import inspect
import textwrap

from rig.config import PROFILES

FIELD_DEFAULT = object()
"""field_help's default: the field's own default value"""


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """The docstring under each field of dataclass `cls`, on one line (read from its source)."""
    body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0].body
    return {node.target.id: " ".join(after.value.value.split()) for node, after in zip(body, body[1:])
            if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str)}


def field_doc(cls: type, name: str) -> str:
    """Field `name`'s docstring, as argparse takes a help text (`%` escaped)."""
    return field_docs(cls)[name].replace("%", "%%")


def field_help(cls: type, name: str, default=FIELD_DEFAULT) -> str:
    """Field `name`'s docstring and the option's default: the field's own, another (`default`), or none (None)."""
    if default is FIELD_DEFAULT:
        default = next(f.default for f in dataclasses.fields(cls) if f.name == name)
    shown = "" if default is None or default is dataclasses.MISSING else f" (default: {default})"
    return field_doc(cls, name) + shown.replace("%", "%%")


def add_profile(parser: argparse.ArgumentParser, what: str = "the sizes and counts of every run") -> None:
    """--profile, one of rig.config.PROFILES, quick by default; `what` says what it chooses."""
    parser.add_argument("--profile", choices=tuple(PROFILES), default="quick",
                        help=f"{what}: {', '.join(PROFILES)} (default: quick)")
