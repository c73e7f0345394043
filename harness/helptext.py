"""The commands' --help, written once: an option that sets a config field takes its help from the docstring under
that field (as CleanRL's Args does through tyro), and --profile's is the same in every command."""

from __future__ import annotations

import argparse
import ast
import functools
from importlib.util import find_spec
from pathlib import Path

from rig.config import PROFILES

FIELD_DEFAULT = object()
"""field_help's default: the field's own default value"""


def _class_node(cls: type | str) -> ast.ClassDef:
    """The class's definition in its module's source; `cls` a class or "module:Class", which is read without
    importing the module (harness.plan's would import Optuna, which --help must not wait for)."""
    module, name = cls.split(":") if isinstance(cls, str) else (cls.__module__, cls.__qualname__)
    tree = ast.parse(Path(find_spec(module).origin).read_text())
    return next(node for node in tree.body if isinstance(node, ast.ClassDef) and node.name == name)


@functools.cache
def field_docs(cls: type | str) -> dict[str, tuple[str, object]]:
    """Each field of dataclass `cls`: the docstring under it, on one line, and its default where that is a
    literal (else FIELD_DEFAULT)."""
    body = _class_node(cls).body
    found = {}
    for node, after in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(after, ast.Expr) \
                and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str):
            try:
                default = ast.literal_eval(node.value) if node.value is not None else FIELD_DEFAULT
            except ValueError:
                default = FIELD_DEFAULT
            found[node.target.id] = (" ".join(after.value.value.split()), default)
    return found


def field_doc(cls: type | str, name: str) -> str:
    """Field `name`'s docstring, as argparse takes a help text (`%` escaped)."""
    return field_docs(cls)[name][0].replace("%", "%%")


def field_help(cls: type | str, name: str, default=FIELD_DEFAULT) -> str:
    """Field `name`'s docstring and the option's default: the field's own, another (`default`), or none (None)."""
    if default is FIELD_DEFAULT:
        default = field_docs(cls)[name][1]
    shown = "" if default is None or default is FIELD_DEFAULT else f" (default: {default})"
    return field_doc(cls, name) + shown.replace("%", "%%")


def add_profile(parser: argparse.ArgumentParser, what: str = "the sizes and counts of every run") -> None:
    """--profile, one of rig.config.PROFILES, quick by default; `what` says what it chooses."""
    parser.add_argument("--profile", choices=tuple(PROFILES), default="quick",
                        help=f"{what}: {', '.join(PROFILES)} (default: quick)")
