"""One study definition per env: `studies/<env>.py` defines `STUDY = StudyDefinition(env="<env>", ...)`.

A new env needs a new file here and nothing else; `harness.definition.StudyDefinition` documents every
field and holds the paper's defaults (search spaces, 40 trials, the limited baselines, 10 confirmation
seeds). The commands above load a definition here and hand it down to the harness, which never imports
this package.
"""

from __future__ import annotations

import importlib
import pkgutil

from harness.definition import StudyDefinition

ENVS = tuple(sorted(m.name.replace("_", "-") for m in pkgutil.iter_modules(__path__)))
"""the envs with a definition here (hyphens for the files' underscores): what `study`, `confirm` and `pbt` accept"""


def load(env: str) -> StudyDefinition:
    """`STUDY` of studies/<env>.py (hyphens as underscores); ValueError naming the defined ones."""
    module = env.replace("-", "_")
    if env not in ENVS:
        raise ValueError(f"no study definition for env {env!r} (studies/{module}.py); defined: {', '.join(ENVS)}")
    definition = importlib.import_module(f"{__name__}.{module}").STUDY
    if definition.env != env:
        raise ValueError(f"studies/{module}.py defines env {definition.env!r}; it must define {env!r}")
    return definition
