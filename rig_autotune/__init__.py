"""The `rig-autotune` command line, above every other package: it drives the trainer (rig), the study
harness and the studies, and nothing imports it."""
