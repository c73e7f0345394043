"""The paper's figures and tables from the study DBs (Optuna storages and their artifact stores), and
nothing else: `python -m reports` (`make report`) writes figures/*.png|pdf and REPORT.md (in the current
folder, or --out).

The DBs are read through harness.records. `figures/` holds one module per figure or table (its data, its pure
gather, its draw, its section; `figures.FIGURES` lists them), `claims/` one module per claim (`claims.CLAIMS`);
`common` the curves they share, `draw` the shared band drawer, `style` the curves' labels and colours,
`markdown` REPORT.md's parts, `build` the files and REPORT.md, a note wherever data is missing.
"""
