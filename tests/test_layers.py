"""The packages import only downward: rig <- harness <- studies <- reports, experiments <- rig_autotune
(the command line), so that the trainer never depends on the harness and nothing on the command line.
Each rule below names what a package must not import, and why."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RULES = {
    "rig": ({"harness", "studies", "reports", "experiments", "rig_autotune"},
            "the trainer knows nothing of Optuna, the studies or what reads its results"),
    "harness": ({"studies", "reports", "experiments", "rig_autotune"},
                "the harness gets study definitions handed down by the commands, and its records serve the readers "
                "above it"),
    "studies": ({"reports", "experiments", "rig_autotune"}, "a definition is data for the commands"),
    "reports": ({"experiments", "rig_autotune"},
                "the reports read the storages through harness.records, never an experiment's code"),
    "experiments": ({"reports", "rig_autotune"},
                    "an experiment reads other studies through harness.records, never through the reports"),
}
"""package: (what it must not import, why)"""


def imported_packages(source: str) -> set[str]:
    """Top-level packages that `source` imports: import statements, and importlib.import_module or
    __import__ of a name written in the code (a module found by name at call time is still imported)."""
    tree = ast.parse(source)
    names = [alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names]
    names += [node.module for node in ast.walk(tree)
              if isinstance(node, ast.ImportFrom) and node.module and not node.level]
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and node.args and getattr(node.func, "attr", getattr(node.func, "id", None)) \
                in ("import_module", "__import__"):
            first = node.args[0]
            if isinstance(first, ast.JoinedStr) and first.values:  # f"studies.{name}"
                first = first.values[0]
            if isinstance(first, ast.Constant) and isinstance(first.value, str):
                names.append(first.value)
    return {name.split(".")[0] for name in names}


def test_every_kind_of_import_is_seen():
    source = ("import studies.nowall\nfrom studies import load\nimport importlib\n"
              "importlib.import_module('reports.build')\nimportlib.import_module(f'experiments.{name}')\n"
              "__import__('rig_autotune')\nfrom . import sibling\n")
    assert imported_packages(source) == {"studies", "importlib", "reports", "experiments", "rig_autotune"}


@pytest.mark.parametrize("package", sorted(RULES))
def test_a_package_imports_nothing_above_it(package):
    forbidden, why = RULES[package]
    upward = {str(path.relative_to(ROOT)): sorted(imported_packages(path.read_text()) & forbidden)
              for path in sorted((ROOT / package).rglob("*.py"))}
    assert {path: names for path, names in upward.items() if names} == {}, why
