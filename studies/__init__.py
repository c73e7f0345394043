"""One study definition per env: `studies/<env>.py` defines `STUDY = StudyDefinition(env="<env>", ...)`.

A new env needs a new file here and nothing else; `harness.definition.StudyDefinition` documents every
field and holds the paper's defaults (search spaces, 40 trials, the limited baselines, 10 confirmation
seeds). The SQLite databases (`<env>.db`) and their artifacts (`<env>.db-artifacts/`) land here too.
"""
