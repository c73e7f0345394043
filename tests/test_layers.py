"""The packages import only downward: rig <- harness <- studies <- reports, experiments <- rig_autotune
(the command line), so that the trainer never depends on the harness and nothing on the command line."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ABOVE = {"rig": {"harness", "studies", "reports", "experiments", "rig_autotune"},
         "harness": {"reports", "experiments", "rig_autotune"},
         "reports": {"rig_autotune"}, "experiments": {"rig_autotune"}, "studies": {"rig_autotune"}}


def imported_packages(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = [alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names]
    names += [node.module for node in ast.walk(tree)
              if isinstance(node, ast.ImportFrom) and node.module and not node.level]
    return {name.split(".")[0] for name in names}


@pytest.mark.parametrize("package", sorted(ABOVE))
def test_a_package_imports_nothing_above_it(package):
    upward = {str(path.relative_to(ROOT)): sorted(imported_packages(path) & ABOVE[package])
              for path in sorted((ROOT / package).rglob("*.py"))}
    assert {path: names for path, names in upward.items() if names} == {}
