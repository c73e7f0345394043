"""What the harness tests share: the command line as a process, the storage as the tests read it,
and waiting for a study's trials to reach a point; and a run folder's rows."""

import csv
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import optuna
import sqlalchemy
from optuna.distributions import FloatDistribution, IntDistribution
from optuna.trial import TrialState

from harness.definition import PAPER_COUNTS, TPE_METHODS, sensitivity_methods
from harness.plan import PLAN_ATTR, StudyPlan, study_name
from studies import load


ROOT = Path(__file__).resolve().parents[1]
COMMAND = [sys.executable, "-m", "rig_autotune"]
TIMING = {"explore_s", "update_s", "eval_s", "vae_s", "wall_s", "explore_cpu_s", "update_cpu_s", "eval_cpu_s",
          "vae_cpu_s", "cpu_s"}
"""the epoch quantities in which two runs of one seed differ"""


def read_rows(path):
    """The rows of a run folder's epochs.csv."""
    with open(path) as f:
        return list(csv.DictReader(f))


def cli(*args, timeout=400):
    return subprocess.run([*COMMAND, *map(str, args)], capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def start(*args, **popen) -> subprocess.Popen:
    """The command in the background, its output (stdout and stderr) in one pipe."""
    return subprocess.Popen([*COMMAND, *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=ROOT, **popen)


def study_of(url, name):
    return optuna.load_study(study_name=name, storage=url)


def sqlite_url(path):
    return f"sqlite:///{path}"


def add_tpe_study(url, env, mode, profile, trials, budget=None) -> optuna.Study:
    """A finished TPE study as the harness stores it: its plan (budget: the trials' count) and a COMPLETE trial per
    (params, value) of `trials`, trial k with seed k, without the series and costs of a real run."""
    plan = StudyPlan.create(load(env), "tpe", mode, profile, budget or len(trials), 30)
    study = optuna.create_study(study_name=study_name(env, mode, profile), storage=url, direction="minimize")
    study.set_user_attr(PLAN_ATTR, plan.to_attr())
    distributions = {"xi": FloatDistribution(*plan.xi, log=True)} if mode == "autotune" else \
        {name: IntDistribution(*getattr(plan, name.lower()), log=True) for name in ("N_e", "N_b", "N_theta")}
    for k, (params, value) in enumerate(trials):
        study.add_trial(optuna.trial.create_trial(
            value=value, params=params, distributions={name: distributions[name] for name in params},
            user_attrs={"method": TPE_METHODS[mode], "mode": mode, "seed": plan.seed + k}))
    return study


def add_sensitivity_study(url, env, profile, effect, seeds) -> None:
    """E5 of `env` as `rig-autotune sensitivity` plans it, finished: the paper's counts scoring 9 to 11 over `seeds`,
    and each limited baseline `effect` worse at every seed (± 0.05), without the series and costs of a real run."""
    methods = sensitivity_methods(load(env))
    study = optuna.create_study(study_name=study_name(env, "sensitivity", profile), storage=url)
    study.set_user_attr(PLAN_ATTR, StudyPlan.create(load(env), "sensitivity", None, profile,
                                                    len(seeds) * len(methods), 30).to_attr())
    reference = np.linspace(9.0, 11.0, len(seeds))
    wobble = 0.05 * np.resize([1.0, -1.0], len(seeds))
    for method in methods:
        values = reference if method.name == PAPER_COUNTS else reference + effect + wobble
        counts = {"N_e": method.counts.n_e, "N_b": method.counts.n_b, "N_theta": method.counts.n_theta}
        for value, seed in zip(values, seeds):
            study.add_trial(optuna.trial.create_trial(
                value=float(value), params=counts,
                distributions={name: IntDistribution(1, 10**6, log=True) for name in counts},
                user_attrs={"method": method.name, "mode": "fixed", "seed": seed}))


def assert_each_interrupted_trial_requeued_once(trials):
    """Every interrupted (FAIL, no error) trial has one WAITING retry, counted by the trial first tried: a
    worker whose parent died may have claimed a retry before it noticed, and then failed and requeued that."""
    def first_tried(t):
        return t.system_attrs.get("failed_trial", t.number)

    interrupted = [t for t in trials if t.state == TrialState.FAIL]
    assert interrupted and all("error" not in t.user_attrs for t in interrupted), \
        [t.user_attrs.get("error") for t in interrupted]
    requeued = {first_tried(t): t for t in trials if t.state == TrialState.WAITING}
    assert sorted(requeued) == sorted({first_tried(t) for t in interrupted})
    assert len(requeued) == sum(t.state == TrialState.WAITING for t in trials)  # one retry each, no more
    return interrupted, requeued


def snapshot(study):
    return study.user_attrs, [(t.number, t.state, t.params, t.values, t.user_attrs, t.system_attrs,
                               t.intermediate_values, t.datetime_start, t.datetime_complete)
                              for t in study.get_trials()]


def tree(path):
    return {str(p.relative_to(path)): p.read_bytes() if p.is_file() else None for p in sorted(Path(path).rglob("*"))}


def harness_files():
    """What the harness may create in the folder a command runs in (the repo, for the tests): databases,
    their locks and artifact folders, a report."""
    return sorted(p.name for p in ROOT.iterdir()
                  if p.suffix == ".db" or ".db-" in p.name or p.name in ("artifacts", "REPORT.md", "figures"))


def running_trials(db, name, parent, epochs=range(1, 10**6), timeout=240):
    """The RUNNING trials of study `name` in SQLite file `db`, once some have reported a number of epochs
    in `epochs` (mid-trial: one reported and one to come is range(1, epochs)); [] if `parent` exits first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and parent.poll() is None:
        time.sleep(0.1)
        if not db.exists():  # reading it earlier would create it
            continue
        try:
            trials = study_of(sqlite_url(db), name).get_trials(states=(TrialState.RUNNING,))
        except (KeyError, sqlalchemy.exc.OperationalError, sqlalchemy.exc.IntegrityError):  # no study yet, or its schema half-made
            continue
        found = [t for t in trials if len(t.intermediate_values) in epochs and "worker" in t.user_attrs]
        if found:
            return found
    return []


def worker_pid(trial) -> int:
    return int(trial.user_attrs["worker"].rsplit(":", 1)[1])


def children(pid: int) -> list[int]:
    """The processes whose parent is `pid`."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # gone meanwhile
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def alive(pid: int) -> bool:
    """Whether the process runs (a zombie, dead and not yet reaped, does not)."""
    try:
        return "zombie" not in Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False


def wait_until_gone(pids, timeout=60) -> float:
    """Seconds until none of `pids` runs; fails after `timeout`."""
    start = time.monotonic()
    while any(alive(pid) for pid in pids):
        assert time.monotonic() - start < timeout, f"still running: {[pid for pid in pids if alive(pid)]}"
        time.sleep(0.1)
    return time.monotonic() - start


def storage_env(url) -> dict:
    return {**os.environ, "RIG_AUTOTUNE_STORAGE": url}
