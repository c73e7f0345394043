"""One study definition per built-in env: `studies/<env>.py` defines `STUDY = StudyDefinition(env="<env>", ...)`.

`harness.definition.StudyDefinition` documents every field and holds the paper's defaults (search spaces, 40
trials, the limited baselines, 10 confirmation seeds), which a user's env (a gymnasium id or `module:Id`) gets
with no file here: a study of one's own env needs nothing edited in this package. The commands above load a
definition here and hand it down to the harness, which never imports this package.
"""

from __future__ import annotations

import importlib
import pkgutil

from harness.definition import StudyDefinition
from rig.envs import CURRICULA, ENV_IDS

ENVS = tuple(sorted(m.name.replace("_", "-") for m in pkgutil.iter_modules(__path__)))
"""the envs with a definition here (hyphens for the files' underscores): what `study`, `confirm` and `pbt` accept"""


def load(env: str) -> StudyDefinition:
    """`STUDY` of studies/<env>.py (hyphens as underscores); for a user's env (any name but the built-in ones,
    which rig.envs resolves and checks), the paper's defaults; ValueError naming the defined ones."""
    module = env.replace("-", "_")
    if env not in ENVS and env not in ENV_IDS and env not in CURRICULA:
        return StudyDefinition(env=env)
    if env not in ENVS:
        raise ValueError(f"no study definition for env {env!r} (studies/{module}.py); defined: {', '.join(ENVS)}, "
                         "or a gymnasium id (module:Id) with the goal interface")
    definition = importlib.import_module(f"{__name__}.{module}").STUDY
    if definition.env != env:
        raise ValueError(f"studies/{module}.py defines env {definition.env!r}; it must define {env!r}")
    return definition
