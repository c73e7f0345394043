"""The Optuna study harness around the trainer (experiment E2 of the paper).

`definition` (what a definition in studies/ holds, and the profile's scale: studies/ loads them and the
commands hand them down), `choices` (the objectives and pruners a command line names, checked without
Optuna), `plan` (what a study runs, stored with it), `storage` (SQLite or PostgreSQL, validated; the claim
lock), `objective` (one trial), `worker` (a worker process), `prepare` (creating the studies), `launch` (the
workers' parent, the progress lines, the dashboard). The trainer (rig/) knows nothing of Optuna.
"""
