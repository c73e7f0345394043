"""The Optuna study harness around the trainer (experiment E2 of the paper).

`definition` (the per-env definitions of studies/ and the profile's scale), `plan` (what a study runs,
stored with it), `storage` (SQLite or PostgreSQL, validated; the claim lock), `objective` (one trial),
`worker` (a worker process), `prepare` (creating the studies), `launch` (the workers' parent, the
progress lines, the dashboard). The trainer (rig/) knows nothing of Optuna.
"""
