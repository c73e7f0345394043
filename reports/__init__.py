"""The paper's figures and tables from the study DBs (Optuna storages and their artifact stores), and
nothing else: `python -m reports` (`make report`) writes figures/*.png|pdf and REPORT.md (in the current
folder, or --out).

`catalog` opens the DBs and reads a study's runs; `gather` has one pure function per figure or table,
from the storage to a frozen dataclass; `draw` turns that into a matplotlib figure; `style` labels and
colours the curves; `build` writes the files and REPORT.md, a note wherever data is missing.
"""
