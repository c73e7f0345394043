"""The study harness end to end, on the smoke profile: real worker processes, real SQLite and
PostgreSQL storages, the real optuna-dashboard."""

import json
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import optuna
import pytest
from optuna.artifacts import FileSystemArtifactStore, download_artifact
from optuna.trial import TrialState
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from harness import objective as objective_module
from harness import worker
from harness.definition import PBT_BEST, PBT_METHOD, Counts, scaled_counts
from harness.objective import run_trial
from harness.pbt import PARAMS
from harness.plan import PLAN_ATTR, StudyPlan
from harness.prepare import prepare_tpe
from harness.records import open_catalog
from harness.storage import resolve
from rig import precision
from rig.checkpoint import load_weights
from rig.config import TrainConfig, make_config
from rig.device import cpu_name
from rig.tensorboard_log import TAGS, VIDEO_TAG
from rig.video import frame_count, strip_name, video_name
from rig_autotune.cli import main as cli_main
from rig.trainer import NonFiniteLossError
from studies import load
from studyrun import (COMMAND, ROOT, alive, assert_each_interrupted_trial_requeued_once, children, cli, harness_files,
                      running_trials, snapshot, sqlite_url, start, storage_env, study_of, tree, worker_pid)

SMOKE = make_config("smoke")
SCALE = SMOKE.n_e / TrainConfig().n_e  # the paper's counts in smoke units
NAMES = ["nowall-fixed-smoke", "nowall-autotune-smoke"]
SERIES = ["epoch", "env", "n_e", "n_b", "n_theta", "neg_elbo", "kl", "recon", "image_distance", "goal_distance",
          "success", "env_steps", "grad_updates", "buffer_size", "buffer_bytes", "wall_s"]


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """Both TPE studies, 8 trials each, 4 workers, a fresh SQLite database."""
    db = tmp_path_factory.mktemp("smoke") / "nowall.db"
    args = ["study", "--env", "nowall", "--mode", "both", "--profile", "smoke", "--trials", 8, "--workers", 4,
            "--db", db]
    result = cli(*args)
    return {"db": db, "url": sqlite_url(db), "args": args, "result": result}


def test_four_workers_finish_both_budgets_without_lock_errors(smoke):
    result = smoke["result"]
    output = result.stdout + result.stderr
    assert result.returncode == 0, output[-3000:]
    assert "locked" not in output.lower()
    for name in NAMES:
        trials = study_of(smoke["url"], name).get_trials()
        assert len(trials) == 8 and all(t.state == TrialState.COMPLETE for t in trials)
        joined = [line for line in output.splitlines() if f"joined {name} with sampler seed" in line]
        assert sorted(int(line.rsplit(" ", 1)[1]) for line in joined) == [0, 1, 2, 3]  # a seed per worker
    assert "took " in result.stderr and "% of trial time" in result.stderr


def test_every_trial_records_its_epochs_costs_and_trajectories(smoke):
    store = FileSystemArtifactStore(f"{smoke['db']}-artifacts")
    for name, mode in zip(NAMES, ("fixed", "autotune")):
        study = study_of(smoke["url"], name)
        seeds = set()
        for t in study.get_trials():
            attrs, config = t.user_attrs, t.user_attrs["config"]
            series, cost = attrs["series"], attrs["cost"]
            assert attrs["method"] == f"tpe-{mode}" and attrs["mode"] == mode == config["mode"]
            assert attrs["seed"] == config["seed"] == t.number
            seeds.add(attrs["seed"])
            assert config["threads"] == 1  # 4 workers on 2 cores
            assert attrs["cpu"] == cpu_name()  # where its costs were measured
            assert config["profile"] == "smoke" and config["env"] == "nowall"
            assert all(len(series[key]) == SMOKE.epochs for key in SERIES)
            assert series["epoch"] == list(range(SMOKE.epochs))
            # Intermediate values are the per-epoch image distances; the value is the mean of the last 3.
            assert t.intermediate_values == dict(enumerate(series["image_distance"]))
            assert t.value == pytest.approx(np.mean(series["image_distance"][-3:]))
            if mode == "fixed":
                expected = {"n_e": max(1, round(t.params["N_e"] * SCALE)),
                            "n_b": max(50, round(t.params["N_b"] * SCALE)),
                            "n_theta": max(1, round(t.params["N_theta"] * SCALE))}
                for key, value in expected.items():
                    assert config[key] == value and series[key] == [value] * SMOKE.epochs
            else:
                assert config["xi"] == t.params["xi"]
                for epoch in range(1, SMOKE.epochs):  # the rule, from the previous epoch's -ELBO
                    n = int(config["xi"] * series["neg_elbo"][epoch - 1])
                    assert series["n_e"][epoch] == series["n_theta"][epoch] == min(max(n, SMOKE.n_min), SMOKE.n_max)
            assert cost["env_steps"] == sum(series["n_e"]) == series["env_steps"][-1]
            assert cost["grad_updates"] == sum(series["n_theta"]) == series["grad_updates"][-1]
            assert cost["peak_buffer_transitions"] == max(series["buffer_size"])
            assert cost["mean_buffer_transitions"] == pytest.approx(np.mean(series["buffer_size"]))
            assert cost["peak_buffer_bytes"] == max(series["buffer_bytes"])
            assert cost["mean_buffer_bytes"] == pytest.approx(np.mean(series["buffer_bytes"]))
            assert cost["wall_s"] >= sum(series["wall_s"]) and cost["cpu_s"] > 0
            metas = {m.filename: m for m in optuna.artifacts.get_all_artifact_meta(t, storage=study._storage)}
            last = SMOKE.epochs - 1  # the one video epoch by default
            assert sorted(metas) == sorted(["trajectories.npz", video_name(last), strip_name(last)])
            assert attrs["video_artifacts"] == {str(last): metas[video_name(last)].artifact_id}
            assert attrs["goal_strip_artifacts"] == {str(last): metas[strip_name(last)].artifact_id}
            meta = metas["trajectories.npz"]
            assert meta.artifact_id == attrs["trajectories_artifact"]
            path = Path(smoke["db"]).parent / f"{name}-{t.number}.npz"
            download_artifact(artifact_store=store, artifact_id=meta.artifact_id, file_path=str(path))
            with np.load(path) as trajectories:
                assert trajectories["positions"].shape == (SMOKE.epochs, SMOKE.eval_episodes,
                                                           SMOKE.max_path_length + 1, 2)
                assert trajectories["goal_positions"].shape == (SMOKE.epochs, SMOKE.eval_episodes, 2)
        assert len(seeds) == 8
        # The best trial keeps its final networks (a replay's input, loaded with weights_only); the others' went.
        [kept] = (Path(f"{smoke['db']}-artifacts") / "weights" / name).iterdir()
        assert kept.name == f"trial-{study.best_trial.number}.pt"
        weights = load_weights(kept)
        assert json.loads(json.dumps(weights.config)) == study.best_trial.user_attrs["config"]
        assert weights.epochs_done == SMOKE.epochs and all((weights.policy, weights.q, weights.q_target, weights.vae))


def test_every_trial_of_both_searches_shares_one_pretrained_vae(smoke):
    # 16 trials of 8 seeds, one pretraining (the plans' vae_seed), whose L every trial records
    assert len(list(Path(f"{smoke['db']}-artifacts", "pretrained").glob("*.pt"))) == 1
    trials = [t for name in NAMES for t in study_of(smoke["url"], name).get_trials()]
    assert len({t.user_attrs["seed"] for t in trials}) == 8
    assert len({json.dumps(t.user_attrs["pretrain"]) for t in trials}) == 1
    assert {t.user_attrs["config"]["vae_seed"] for t in trials} == {load("nowall").seed}


def test_rerunning_the_same_command_adds_and_changes_nothing(smoke):
    before = [snapshot(study_of(smoke["url"], name)) for name in NAMES]
    result = cli(*smoke["args"])
    assert result.returncode == 0, result.stderr[-2000:]
    assert "joined" not in result.stderr  # no worker was started
    assert [snapshot(study_of(smoke["url"], name)) for name in NAMES] == before


def served(db, names) -> tuple[dict[str, dict], dict[tuple[str, int], tuple[str, bytes]]]:
    """What optuna-dashboard, started by `rig-autotune dashboard` on `db`, serves of each study: its detail JSON, and
    by (study, trial number) each trial's video artifact that the detail lists, as its content type and bytes."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    server = subprocess.Popen([*COMMAND, "dashboard", "--db", str(db), "--port", str(port)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
    try:
        summaries = None
        for _ in range(120):
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/studies", timeout=5) as response:
                    summaries = json.load(response)["study_summaries"]
                break
            except OSError:
                time.sleep(0.5)
        assert summaries is not None, "optuna-dashboard did not answer"
        ids = {s["study_name"]: s["study_id"] for s in summaries}
        details, videos = {}, {}
        for name in names:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/studies/{ids[name]}?after=0", timeout=30) as r:
                details[name] = json.load(r)
            for trial in details[name]["trials"]:
                for artifact in trial["artifacts"]:
                    if artifact["filename"].startswith("video-"):
                        url = f"http://127.0.0.1:{port}/artifacts/{ids[name]}/{trial['trial_id']}/{artifact['artifact_id']}"
                        with urllib.request.urlopen(url, timeout=30) as r:
                            videos[name, trial["number"]] = (r.headers["Content-Type"], r.read())
        return details, videos
    finally:
        server.terminate()
        server.wait(30)


def test_optuna_dashboard_serves_the_studies_and_each_trials_video(smoke):
    details, videos = served(smoke["db"], NAMES)
    for name, detail in details.items():
        stored = study_of(smoke["url"], name).get_trials()
        assert [(t["number"], t["state"], t["values"]) for t in detail["trials"]] == \
               [(t.number, "Complete", t.values) for t in stored]
        for t in stored:  # the video it lists, fetched through its API: one episode of the last epoch
            content_type, video = videos[name, t.number]
            assert content_type == "image/webp" and frame_count(video) == SMOKE.max_path_length + 1


def test_tensorboard_shows_every_trial_by_study_and_number(smoke):
    """The event files of each trial, read back by TensorBoard's own reader, hold its series under every tag; a
    `tensorboard --logdir` on their folder serves every trial's scalars."""
    folder = Path(f"{smoke['db']}-artifacts") / "tensorboard"
    runs = {f"{name}/trial-{t.number}": t for name in NAMES for t in study_of(smoke["url"], name).get_trials()}
    for run, t in runs.items():
        board = EventAccumulator(str(folder / run), size_guidance={"scalars": 0, "images": 0})
        board.Reload()
        series = t.user_attrs["series"]
        for field, tag in TAGS.items():
            scalars = board.Scalars(tag)
            assert [s.step for s in scalars] == series["epoch"]
            np.testing.assert_allclose([s.value for s in scalars], series[field], rtol=1e-6)
        assert [image.step for image in board.Images(VIDEO_TAG)] == [SMOKE.epochs - 1]
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    server = subprocess.Popen([str(Path(sys.executable).parent / "tensorboard"), "--logdir", str(folder), "--host",
                               "127.0.0.1", "--port", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        tags = {}
        for _ in range(120):  # it reads the folder after it starts answering
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/data/plugin/scalars/tags", timeout=5) as r:
                    tags = json.load(r)
            except OSError:
                pass
            if set(tags) == set(runs) and all(len(t) == len(TAGS) for t in tags.values()):
                break
            time.sleep(0.5)
        assert set(tags) == set(runs) and all(set(t) == set(TAGS.values()) for t in tags.values())
    finally:
        server.terminate()
        server.wait(30)


def test_enjoy_replays_a_studys_best_trial_and_refuses_a_trial_without_weights(smoke, tmp_path, capsys):
    study = study_of(smoke["url"], NAMES[1])
    cli_main(["enjoy", "--study", NAMES[1], "--db", str(smoke["db"]), "--episodes", "2", "--out",
              str(tmp_path / "best.webp")])
    assert f"trial-{study.best_trial.number}.pt: {SMOKE.epochs} epochs of nowall" in capsys.readouterr().out
    assert frame_count((tmp_path / "best.webp").read_bytes()) == 2 * (SMOKE.max_path_length + 1)
    other = next(t.number for t in study.get_trials() if t.number != study.best_trial.number)
    with pytest.raises(SystemExit) as stop:
        cli_main(["enjoy", "--study", NAMES[1], "--db", str(smoke["db"]), "--trial", str(other)])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and len(err.strip().splitlines()) == 1
    assert f"trial {other} of {NAMES[1]} kept no weights" in err and "--keep-weights all" in err


def test_confirm_runs_the_best_values_and_the_baselines_per_seed(smoke):
    result = cli("confirm", "--env", "nowall", "--profile", "smoke", "--seeds", 1, "--workers", 2, "--db", smoke["db"])
    assert result.returncode == 0, result.stderr[-3000:]
    confirm = study_of(smoke["url"], "nowall-confirm-smoke")
    runs = {t.user_attrs["method"]: t for t in confirm.get_trials()}
    assert len(confirm.get_trials()) == 5 and all(t.state == TrialState.COMPLETE for t in runs.values())
    assert {t.user_attrs["seed"] for t in runs.values()} == {1000}
    assert runs["optuna-best-fixed"].params == study_of(smoke["url"], NAMES[0]).best_trial.params
    assert runs["optuna-best-xi"].params == study_of(smoke["url"], NAMES[1]).best_trial.params
    assert runs["optuna-best-xi"].user_attrs["config"]["mode"] == "autotune"
    limited = {name: runs[name].user_attrs["config"] for name in
               ("limited-exploration", "limited-buffer", "limited-updates")}
    assert [(c["n_e"], c["n_b"], c["n_theta"]) for c in limited.values()] == \
           [(2, 5000, 100), (100, 50, 100), (100, 5000, 2)]  # the paper's counts over 60, N_b >= 50
    before = snapshot(confirm)
    again = cli("confirm", "--env", "nowall", "--profile", "smoke", "--seeds", 1, "--db", smoke["db"])
    assert again.returncode == 0 and snapshot(study_of(smoke["url"], "nowall-confirm-smoke")) == before


def test_confirm_rerun_while_runs_still_wait_adds_and_changes_nothing(smoke, tmp_path):
    """A confirmation stopped early leaves WAITING runs, whose planned values are not yet their params."""
    from harness.prepare import prepare_confirm
    from harness.storage import resolve

    db = tmp_path / "copy.db"
    with sqlite3.connect(smoke["db"]) as source, sqlite3.connect(db) as copy:
        source.backup(copy)
    target = resolve("nowall", str(db), None, None, must_exist=True)
    name = prepare_confirm(target, load("nowall"), "smoke", 1, 30)
    before = snapshot(study_of(sqlite_url(db), name))
    assert prepare_confirm(target, load("nowall"), "smoke", 1, 30) == name
    assert snapshot(study_of(sqlite_url(db), name)) == before


def test_confirm_of_some_methods_runs_only_those_and_a_rerun_without_adds_the_rest(smoke, tmp_path):
    from harness.prepare import prepare_confirm

    db = tmp_path / "copy.db"
    with sqlite3.connect(smoke["db"]) as source, sqlite3.connect(db) as copy:
        source.backup(copy)
    url, target = sqlite_url(db), resolve("nowall", str(db), None, None, must_exist=True)
    if "nowall-confirm-smoke" in optuna.get_all_study_names(url):  # test_confirm_runs_... made it in the fixture's DB
        optuna.delete_study(study_name="nowall-confirm-smoke", storage=url)
    with pytest.raises(ValueError, match="--methods optuna-best-x: the confirmation of nowall here runs "
                                         "optuna-best-fixed, optuna-best-xi, limited-exploration"):
        prepare_confirm(target, load("nowall"), "smoke", 2, 30, methods=("optuna-best-fixed", "optuna-best-x"))
    assert "nowall-confirm-smoke" not in optuna.get_all_study_names(url)  # refused before anything was written
    best = ("optuna-best-fixed", "optuna-best-xi")
    name = prepare_confirm(target, load("nowall"), "smoke", 2, 30, methods=best)
    study = study_of(url, name)
    assert study.user_attrs["plan"]["budget"] == 4
    assert [(t.user_attrs["method"], t.user_attrs["seed"]) for t in study.get_trials()] == \
           [(method, seed) for seed in (1000, 1001) for method in best]
    first = snapshot(study)[1]
    prepare_confirm(target, load("nowall"), "smoke", 2, 30)  # all five methods: the other three join
    study = study_of(url, name)
    assert study.user_attrs["plan"]["budget"] == 10 and snapshot(study)[1][:4] == first
    assert sorted(t.user_attrs["method"] for t in study.get_trials()[4:]) == \
           sorted(["limited-exploration", "limited-buffer", "limited-updates"] * 2)


def test_sensitivity_plans_the_papers_counts_and_each_limited_baseline_per_seed_for_any_env(tmp_path, capsys):
    """E5 needs no other study: a user's env gets the paper's default counts as its reference, nowall the paper's
    selected ones; a rerun with more seeds adds their runs, one whose reference changed is refused."""
    import dataclasses

    from harness.definition import DEFAULT_COUNTS, LIMITED_BASELINES, PAPER_COUNTS, PaperResult, StudyDefinition
    from harness.prepare import prepare_sensitivity

    target = resolve(None, str(tmp_path / "e5.db"), None, None, must_exist=False)
    mine = StudyDefinition(env="myenv:SquareReach-v0")
    name = prepare_sensitivity(target, mine, "smoke", 2, 30)
    assert name == "myenv-SquareReach-v0-sensitivity-smoke"
    study = study_of(target.url, name)
    plan = StudyPlan.from_study(study)
    assert (plan.kind, plan.env, plan.budget, plan.vae_seed, plan.mode) == ("sensitivity", mine.env, 8, None, None)
    methods = [DEFAULT_COUNTS, *(b.name for b in LIMITED_BASELINES)]
    trials = study.get_trials()
    assert [(t.user_attrs["method"], t.user_attrs["seed"], t.user_attrs["mode"]) for t in trials] == \
           [(method, seed, "fixed") for seed in (1000, 1001) for method in methods]
    assert trials[0].system_attrs["fixed_params"] == {"N_e": 3000, "N_b": 300_000, "N_theta": 3000}
    assert trials[1].system_attrs["fixed_params"] == {"N_e": 100, "N_b": 300_000, "N_theta": 6000}
    prepare_sensitivity(target, mine, "smoke", 3, 30)
    assert StudyPlan.from_study(study_of(target.url, name)).budget == 12
    assert len(study_of(target.url, name).get_trials()) == 12
    assert "budget raised from 8 to 12 planned runs" in capsys.readouterr().err
    nowall = prepare_sensitivity(target, load("nowall"), "smoke", 1, 30)
    reference = study_of(target.url, nowall).get_trials()[0]
    counts = load("nowall").paper.counts
    assert reference.user_attrs["method"] == PAPER_COUNTS
    assert reference.system_attrs["fixed_params"] == {"N_e": counts.n_e, "N_b": counts.n_b, "N_theta": counts.n_theta}
    other = dataclasses.replace(load("nowall"), paper=PaperResult(xi=1.0, counts=Counts(n_e=1, n_b=2, n_theta=3)))
    before = snapshot(study_of(target.url, nowall))
    with pytest.raises(ValueError, match="study nowall-sensitivity-smoke already ran paper-counts with .*, but it "
                                         "would now run .*'N_e': 1, .*; use another --db for the new values"):
        prepare_sensitivity(target, other, "smoke", 1, 30)
    assert snapshot(study_of(target.url, nowall)) == before


def add_pbt_study(url, members):
    """A PBT study as harness.pbt records it: per member its objective and its lineage's counts of every
    epoch in the paper's units (the series holds them in smoke's, the params the last epoch's)."""
    plan = StudyPlan.create(load("nowall"), "pbt", "fixed", "smoke", len(members), 30)
    study = optuna.create_study(study_name="nowall-pbt-smoke", storage=url, direction="minimize")
    study.set_user_attr(PLAN_ATTR, plan.to_attr())
    ranges = dict(zip(PARAMS, (plan.n_e, plan.n_b, plan.n_theta)))
    for member, (value, schedule) in enumerate(members):
        scaled = [scaled_counts(Counts(*counts), "smoke") for counts in schedule]
        series = {"epoch": list(range(len(schedule))), **{key: [c[key] for c in scaled] for key in scaled[0]}}
        study.add_trial(optuna.trial.create_trial(
            value=value, params=dict(zip(PARAMS, schedule[-1])),
            distributions={k: optuna.distributions.IntDistribution(*ranges[k], log=True) for k in PARAMS},
            user_attrs={"method": PBT_METHOD, "mode": "fixed", "seed": member, "member": member, "series": series}))
    return study


def test_confirm_replays_the_best_pbt_lineage_at_each_seed_also_in_a_study_confirmed_before(smoke, tmp_path):
    from harness.prepare import prepare_confirm

    db = tmp_path / "copy.db"
    with sqlite3.connect(smoke["db"]) as source, sqlite3.connect(db) as copy:
        source.backup(copy)
    url, target = sqlite_url(db), resolve("nowall", str(db), None, None, must_exist=True)
    name = prepare_confirm(target, load("nowall"), "smoke", 1, 30)  # before PBT: the five methods
    assert study_of(url, name).user_attrs["plan"]["budget"] == 5
    # 1234 and 777 are 20.6 and 12.9 in smoke's units: the replay must train PBT's 21 and 13.
    best = ((1234, 5000, 777), (1200, 3000, 600), (3000, 12000, 300))
    pbt = add_pbt_study(url, [(0.9, ((100, 3000, 100),) * 3), (0.4, best), (0.6, ((6000, 300_000, 6000),) * 3)])
    result = cli("confirm", "--env", "nowall", "--profile", "smoke", "--seeds", 1, "--db", db)
    assert result.returncode == 0, result.stderr[-3000:]
    confirm = study_of(url, name)
    assert confirm.user_attrs["plan"]["budget"] == 6  # the confirmation made before gains the run
    replays = [t for t in confirm.get_trials() if t.user_attrs["method"] == PBT_BEST]
    assert [(t.state, t.user_attrs["seed"]) for t in replays] == [(TrialState.COMPLETE, 1000)]
    lineage, series = pbt.trials[1].user_attrs["series"], replays[0].user_attrs["series"]
    assert [series[k] for k in ("n_e", "n_b", "n_theta")] == [lineage[k] for k in ("n_e", "n_b", "n_theta")]
    assert series["n_e"] == [21, 20, 50] and series["n_theta"] == [13, 10, 5]
    assert replays[0].params == pbt.trials[1].params and replays[0].user_attrs["config"]["mode"] == "fixed"
    assert len(confirm.get_trials()) == 6
    prepare_confirm(target, load("nowall"), "smoke", 2, 30)  # a second seed plans the replay there too
    planned = {t.user_attrs["seed"]: t.user_attrs["schedule"] for t in study_of(url, name).get_trials()
               if t.user_attrs["method"] == PBT_BEST}
    assert planned == {1000: [list(c) for c in ((1260, 4980, 780), *best[1:])], 1001: planned[1000]}


MO_NAMES = ["nowall-fixed-mo-cost-smoke", "nowall-autotune-mo-cost-smoke"]


def test_a_multi_objective_study_minimises_distance_and_cost_in_studies_of_its_own(tmp_path):
    db, url = tmp_path / "mo.db", sqlite_url(tmp_path / "mo.db")
    args = ["study", "--env", "nowall", "--profile", "smoke", "--trials", 3, "--workers", 2,
            "--objectives", "distance,cost", "--db", db]
    result = cli(*args)
    assert result.returncode == 0, result.stderr[-3000:]
    assert optuna.get_all_study_names(url) == MO_NAMES  # never the single-objective studies' names
    for name in MO_NAMES:
        study = study_of(url, name)
        assert study.directions == [optuna.study.StudyDirection.MINIMIZE] * 2
        assert study.metric_names == ["final image distance", "SAC gradient updates + env steps (paper units)"]
        assert study.user_attrs["plan"]["objectives"] == ["distance", "cost"]
        trials = study.get_trials()
        assert len(trials) == 3 and all(t.state == TrialState.COMPLETE for t in trials)
        for t in trials:
            series = t.user_attrs["series"]
            assert t.values[0] == pytest.approx(np.mean(series["image_distance"][-3:]))
            # the paper's units: smoke's counts are the paper's / 60
            assert t.values[1] == pytest.approx((sum(series["n_theta"]) + sum(series["n_e"])) * 60)
            assert t.intermediate_values == {}  # Optuna has no intermediate values for several objectives
        front = study.best_trials
        assert front and all(not (o.values[0] <= t.values[0] and o.values[1] <= t.values[1] and o.values != t.values)
                             for t in front for o in trials)
        assert f"{name}: 3/3 done, 0 failed, Pareto front of {len(front)} trials" in result.stderr
    before = [snapshot(study_of(url, name)) for name in MO_NAMES]
    again = cli(*args)
    assert again.returncode == 0 and "joined" not in again.stderr
    refused = cli("confirm", "--profile", "smoke", "--objectives", "distance,cost", "--db", db, timeout=60)
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1
    assert "a multi-objective study has a Pareto front" in refused.stderr
    assert [snapshot(study_of(url, name)) for name in MO_NAMES] == before
    # optuna-dashboard sees two minimised objectives, their names and the front
    for name, detail in served(db, MO_NAMES)[0].items():
        assert detail["directions"] == ["minimize", "minimize"]
        assert detail["objective_names"] == study_of(url, name).metric_names
        assert sorted(t["number"] for t in detail["best_trials"]) == \
               sorted(t.number for t in study_of(url, name).best_trials)
    # CPU seconds instead: another study again
    cpu = cli("study", "--env", "nowall", "--profile", "smoke", "--mode", "autotune", "--trials", 1, "--workers", 4,
              "--objectives", "distance,cpu", "--db", db)
    assert cpu.returncode == 0, cpu.stderr[-3000:]
    assert "1 worker x 1 thread(s)" in cpu.stderr  # of the 4 asked for: no more workers than trials left
    [trial] = study_of(url, "nowall-autotune-mo-cpu-smoke").get_trials()
    assert trial.values[1] == trial.user_attrs["cost"]["cpu_s"] > 0


def test_a_worker_killed_mid_trial_is_retried_and_the_budget_still_met(tmp_path):
    db = tmp_path / "kill.db"
    parent = start("study", "--env", "nowall", "--mode", "autotune", "--profile", "smoke", "--trials", 4, "--workers", 2,
                   "--heartbeat", 2, "--db", db)
    # Mid-trial: an epoch of its three is reported and at least one is to come.
    running = running_trials(db, NAMES[1], parent, epochs=range(1, SMOKE.epochs))
    assert running, "no trial was seen running"
    victim = running[0]
    os.kill(worker_pid(victim), signal.SIGKILL)
    output, _ = parent.communicate(timeout=300)
    assert parent.returncode == 0, output[-3000:]
    assert "killed by SIGKILL; starting it again" in output
    trials = study_of(sqlite_url(db), NAMES[1]).get_trials()
    assert sum(t.state == TrialState.COMPLETE for t in trials) == 4
    assert [t.number for t in trials if t.state == TrialState.FAIL] == [victim.number]
    [retry] = [t for t in trials if t.system_attrs.get("failed_trial") == victim.number]
    assert retry.state == TrialState.COMPLETE
    assert retry.params == victim.params and retry.user_attrs["seed"] == victim.user_attrs["seed"]


def _ignore_sigint():
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.parametrize("sent,sigint_ignored,workers", [(signal.SIGINT, False, 2), (signal.SIGTERM, False, 1),
                                                         (signal.SIGHUP, False, 1), (signal.SIGTERM, True, 1)])
def test_a_stop_signal_stops_the_workers_and_a_rerun_resumes(tmp_path, sent, sigint_ignored, workers):
    """Ctrl-C, `timeout` or systemd, a closed terminal: the workers stop with the parent, their trials requeued.
    Also when the parent was started with SIGINT ignored, as `cmd &` in a script starts it (its workers
    inherit that, and the parent stops them with a SIGINT). Ctrl-C's case has two workers and resumes; the
    others need one (each worker is a new process that imports torch)."""
    db = tmp_path / "interrupt.db"
    args = ["study", "--env", "nowall", "--mode", "fixed", "--profile", "smoke", "--trials", 4, "--workers", workers,
            "--db", db]
    parent = start(*args, preexec_fn=_ignore_sigint if sigint_ignored else None)
    assert running_trials(db, NAMES[0], parent), "no trial was seen running"
    pids = children(parent.pid)
    for pid in pids:  # the storage URL, which may hold a password, is in their environment only
        assert "sqlite://" not in Path(f"/proc/{pid}/cmdline").read_text()
        assert f"RIG_AUTOTUNE_STORAGE=sqlite:///{db}" in Path(f"/proc/{pid}/environ").read_text().split("\0")
    parent.send_signal(sent)
    output, _ = parent.communicate(timeout=120)
    assert parent.returncode == 128 + sent and f"interrupted by {sent.name}" in output, output[-3000:]
    assert len(pids) == workers and not any(alive(pid) for pid in pids)  # the parent waited for them
    trials = study_of(sqlite_url(db), NAMES[0]).get_trials()
    assert not [t for t in trials if t.state == TrialState.RUNNING]
    interrupted, requeued = assert_each_interrupted_trial_requeued_once(trials)
    if sent != signal.SIGINT:  # resuming is the same after any of them
        return
    resumed = cli(*args)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    trials = study_of(sqlite_url(db), NAMES[0]).get_trials()
    assert sum(t.state == TrialState.COMPLETE for t in trials) == 4 and len(trials) == 4 + len(interrupted)
    for number, retry in requeued.items():
        finished = study_of(sqlite_url(db), NAMES[0]).trials[retry.number]
        assert finished.state == TrialState.COMPLETE and finished.params == trials[number].params


def test_a_drain_lets_the_running_trials_finish_starts_no_other_and_a_rerun_goes_on(tmp_path):
    """SIGUSR1 (a batch job's time limit): the trials running then complete, none fails or is requeued, no
    worker takes another, and the command says so and exits 128 + SIGUSR1."""
    db = tmp_path / "drain.db"
    # A smoke trial takes a few seconds, so a budget the workers could claim before the signal reaches them
    # (a loaded CI machine: 4 was) would end the study at exit 0; 16 leaves room.
    budget = 16
    args = ["study", "--env", "nowall", "--mode", "fixed", "--profile", "smoke", "--trials", budget, "--workers", 2,
            "--db", db]
    parent = start(*args)
    running = running_trials(db, NAMES[0], parent)
    assert running, "no trial was seen running"
    pids = children(parent.pid)
    parent.send_signal(signal.SIGUSR1)
    output, _ = parent.communicate(timeout=300)
    assert parent.returncode == 128 + signal.SIGUSR1 and "drained by SIGUSR1" in output, output[-3000:]
    assert not any(alive(pid) for pid in pids)
    trials = study_of(sqlite_url(db), NAMES[0]).get_trials()
    assert {t.number for t in running} <= {t.number for t in trials if t.state == TrialState.COMPLETE}
    assert all(t.state == TrialState.COMPLETE for t in trials) and len(trials) < budget, [t.state for t in trials]
    resumed = cli(*args)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    trials = study_of(sqlite_url(db), NAMES[0]).get_trials()
    assert len(trials) == budget and all(t.state == TrialState.COMPLETE for t in trials)


@pytest.fixture(scope="module")
def postgres_url():
    """A fresh database on a PostgreSQL server on 127.0.0.1 (scripts/start-postgres.sh installs and starts
    one; .ci/run does the same)."""
    import sqlalchemy

    # CI installs it, so there a server that does not start is a failure, not a skip.
    give_up = pytest.fail if os.environ.get("CI") else pytest.skip
    try:
        started = subprocess.run(["bash", str(ROOT / "scripts" / "start-postgres.sh")], capture_output=True,
                                 text=True, timeout=900)
    except subprocess.TimeoutExpired:
        give_up("PostgreSQL could not be installed in 15 minutes")
    if started.returncode != 0:
        give_up(f"cannot start PostgreSQL: {(started.stderr.strip().splitlines() or ['?'])[-1]}")
    server = started.stdout.strip()
    name = f"rig_test_{os.getpid()}"
    admin = sqlalchemy.create_engine(server, isolation_level="AUTOCOMMIT")
    with admin.connect() as connection:
        connection.execute(sqlalchemy.text(f"DROP DATABASE IF EXISTS {name}"))
        connection.execute(sqlalchemy.text(f"CREATE DATABASE {name}"))
    yield server.rsplit("/", 1)[0] + "/" + name
    with admin.connect() as connection:
        connection.execute(sqlalchemy.text(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)"))
    admin.dispose()


def test_the_smoke_study_on_postgresql(postgres_url, tmp_path):
    result = cli("study", "--env", "nowall", "--mode", "fixed", "--profile", "smoke", "--trials", 8, "--workers", 2,
                 "--storage", postgres_url, "--artifacts", tmp_path / "artifacts")
    assert result.returncode == 0, result.stderr[-3000:]
    trials = study_of(postgres_url, NAMES[0]).get_trials()
    assert len(trials) == 8 and all(t.state == TrialState.COMPLETE for t in trials)
    for t in trials:
        assert {"method", "mode", "seed", "config", "series", "cost", "trajectories_artifact"} <= set(t.user_attrs)
        assert len(t.intermediate_values) == SMOKE.epochs
        assert (tmp_path / "artifacts" / t.user_attrs["trajectories_artifact"]).is_file()
    # The report reads it from the URL alone, the artifact folder named by the study.
    catalog = open_catalog([], [postgres_url])
    [ref] = catalog.studies
    assert catalog.read == (postgres_url,) and ref.artifacts == tmp_path / "artifacts"
    assert ref.trajectories(trials[0].user_attrs["trajectories_artifact"])["positions"].shape[0] == SMOKE.epochs
    report = subprocess.run([sys.executable, "-m", "reports", "--profile", "smoke", "--out", tmp_path / "report"],
                            capture_output=True, text=True, cwd=ROOT, env=storage_env(postgres_url), timeout=300)
    assert report.returncode == 0, report.stderr[-2000:]
    assert f"`{postgres_url}`: `{NAMES[0]}`" in (tmp_path / "report" / "REPORT.md").read_text()


def _not_sqlite(path):
    path.write_text("just some notes\n")


def _other_sqlite(path):
    with sqlite3.connect(path) as connection:
        connection.execute("CREATE TABLE notes (text TEXT)")


@pytest.mark.parametrize("args, prepare, message", [
    (["study", "--env", "nosuch", "--db", "{tmp}/a.db"], None, "rig-autotune: error: unknown env 'nosuch'"),
    # an env of rig/ without a study definition is refused with the list of those that have one, and only those
    (["study", "--env", "multicolor", "--db", "{tmp}/a.db"], None,
     "no study definition for env 'multicolor' (studies/multicolor.py); defined: multipush, multiwall, "
     "nav-curriculum, nowall, push, robot-curriculum, or a gymnasium id (module:Id) with the goal interface"),
    (["study", "--trials", "0", "--db", "{tmp}/a.db"], None, "argument --trials: must be >= 1, got 0"),
    (["study", "--objectives", "foo", "--db", "{tmp}/a.db"], None, "--objectives 'foo': choose distance, or"),
    (["study", "--objectives", "cost,distance", "--db", "{tmp}/a.db"], None, "--objectives 'cost,distance'"),
    (["study", "--objectives", "distance,cost,cpu", "--db", "{tmp}/a.db"], None, "--objectives 'distance,cost,cpu'"),
    (["study", "--pruner", "asha", "--db", "{tmp}/a.db"], None, "argument --pruner: invalid choice: 'asha'"),
    (["study", "--pruner", "median", "--objectives", "distance,cost", "--db", "{tmp}/a.db"], None,
     "--pruner median: a multi-objective study (--objectives distance,cost) reports no intermediate values"),
    (["study", "--db", "{tmp}/folder"], lambda p: p.mkdir(), "is a directory"),
    (["study", "--db", "{tmp}/folder"], _not_sqlite, "is not a SQLite database"),
    (["study", "--db", "{tmp}/folder"], _other_sqlite, "is a SQLite database but not an Optuna storage"),
    (["study", "--storage", "postgresql://rig:secret@127.0.0.1:1/rig"], None, "cannot connect to storage"),
    (["study", "--db", "{tmp}/no/such/folder.db"], None, "does not exist"),
    (["study", "--reevaluate", "0", "--db", "{tmp}/a.db"], None, "argument --reevaluate: must be >= 1, got 0"),
    (["study", "--trials", "2", "--reevaluate", "3", "--profile", "smoke", "--db", "{tmp}/a.db"], None,
     "--reevaluate 3: the search has 2 trials, fewer than the 3 to rerun"),
    (["study", "--trials", "2001", "--reevaluate", "1", "--db", "{tmp}/a.db"], None,
     "--reevaluate: the reruns' seeds [2000] (reevaluate_seeds of studies/nowall.py) are among the search's"),
    (["study", "--objectives", "distance,cost", "--reevaluate", "1", "--db", "{tmp}/a.db"], None,
     "--reevaluate: a multi-objective study (--objectives distance,cost) has a Pareto front"),
    (["confirm", "--env", "nav-curriculum", "--reevaluated", "--db", "{tmp}/a.db"], None,
     "--reevaluated: nav-curriculum confirms the values its definition gives"),
    (["confirm", "--env", "nav-curriculum", "--common-xi-from", "{tmp}/a.db", "--db", "{tmp}/b.db"], None,
     "the common ξ needs the finished TPE study over ξ of every E2 env; missing: `push-autotune-quick`"),
    (["confirm", "--profile", "smoke", "--db", "{tmp}/a.db"], None, "does not exist; run `rig-autotune study` first"),
    (["confirm", "--methods", "optuna-best-xi,", "--db", "{tmp}/a.db"], None,
     "argument --methods: comma-separated names, none empty, got 'optuna-best-xi,'"),
    (["worker", "--study", "nowall-fixed-quick", "--db", "{tmp}/folder"], _other_sqlite, "not an Optuna storage"),
])
def test_bad_input_is_one_line_exit_2_and_changes_nothing(tmp_path, args, prepare, message):
    if prepare is not None:
        prepare(tmp_path / "folder")
    before, studies_before = tree(tmp_path), harness_files()
    result = cli(*[arg.format(tmp=tmp_path) for arg in args], timeout=60)
    assert result.returncode == 2
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert "secret" not in result.stderr
    assert tree(tmp_path) == before and harness_files() == studies_before


def test_bad_input_on_an_existing_storage_changes_nothing(smoke):
    before = [snapshot(study_of(smoke["url"], name)) for name in NAMES]
    for args, message in [(["worker", "--study", "nosuch", "--db", smoke["db"]], "no study 'nosuch'"),
                          (["confirm", "--profile", "quick", "--db", smoke["db"]], "no study nowall-fixed-quick")]:
        result = cli(*args, timeout=60)
        assert result.returncode == 2 and message in result.stderr
        assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert [snapshot(study_of(smoke["url"], name)) for name in NAMES] == before
    assert optuna.get_all_study_names(smoke["url"]).count("nowall-confirm-quick") == 0


def test_a_bf16_study_runs_every_trial_in_bf16_and_is_refused_where_a_device_lacks_it(tmp_path, monkeypatch, capsys):
    target = resolve("nowall", str(tmp_path / "bf16.db"), None, None, must_exist=False)
    [name] = prepare_tpe(target, load("nowall"), ["autotune"], "smoke", budget=1, heartbeat_s=30, bf16=True)
    study = study_of(target.url, name)
    plan = StudyPlan.from_study(study)
    assert plan.bf16
    study.optimize(lambda trial: run_trial(trial, plan, FileSystemArtifactStore(str(tmp_path)), threads=1), n_trials=1)
    config = study.trials[0].user_attrs["config"]
    assert study.trials[0].state == TrialState.COMPLETE and config["sac_bf16"] and config["vae_bf16"]
    with pytest.raises(ValueError, match="bf16: stored True, now False"):  # a study keeps its precision
        prepare_tpe(target, load("nowall"), ["autotune"], "smoke", budget=1, heartbeat_s=30)
    old = {k: v for k, v in study.user_attrs[PLAN_ATTR].items() if k != "bf16"}  # a plan stored before the field
    study.set_user_attr(PLAN_ATTR, old)
    assert not StudyPlan.from_study(study).bf16
    study.set_user_attr(PLAN_ATTR, plan.to_attr())

    monkeypatch.setattr(precision, "native", lambda device: False)
    before = snapshot(study)
    for args in (["study", "--bf16", "--env", "nowall", "--profile", "smoke", "--db", str(tmp_path / "new.db")],
                 ["worker", "--study", name, "--db", str(tmp_path / "bf16.db")]):
        with pytest.raises(SystemExit) as stopped:
            cli_main(args)
        assert stopped.value.code == 2
        assert "does not compute bfloat16 natively" in capsys.readouterr().err
    assert snapshot(study_of(target.url, name)) == before and not (tmp_path / "new.db").exists()


def test_the_trial_callback_honours_a_pruner(tmp_path):
    plan = StudyPlan.create(load("nowall"), "tpe", "autotune", "smoke", budget=1, heartbeat_s=30)
    study = optuna.create_study(pruner=optuna.pruners.ThresholdPruner(upper=0.0))  # every distance is > 0
    study.optimize(lambda trial: run_trial(trial, plan, FileSystemArtifactStore(str(tmp_path)), threads=1), n_trials=1)
    [trial] = study.trials
    assert trial.state == TrialState.PRUNED and list(trial.intermediate_values) == [0]
    assert trial.user_attrs["series"]["epoch"] == [0] and "error" not in trial.user_attrs
    assert (tmp_path / trial.user_attrs["trajectories_artifact"]).is_file()


def test_a_pruned_study_stops_hopeless_trials_with_their_epochs_and_counts_them_in_its_budget(tmp_path):
    db = tmp_path / "pruned.db"
    args = ["study", "--env", "nowall", "--mode", "fixed", "--profile", "smoke", "--trials", 12, "--workers", 1,
            "--pruner", "median", "--db", db]
    target, definition = resolve("nowall", str(db), None, None, must_exist=False), load("nowall")
    [name] = prepare_tpe(target, definition, ["fixed"], "smoke", budget=12, heartbeat_s=30, pruner="median")
    study = study_of(target.url, name)
    # The median pruner's 10 start-up trials, as good as can be (every real distance is > 0): each real
    # trial is then pruned at its first check, epoch 1 of smoke's 3 (a third of them are its warm-up).
    ranges = {"N_e": definition.n_e, "N_b": definition.n_b, "N_theta": definition.n_theta}
    for k in range(10):
        study.add_trial(optuna.create_trial(
            params={p: low + k for p, (low, _) in ranges.items()}, value=0.0, intermediate_values={0: 0.0, 1: 0.0, 2: 0.0},
            distributions={p: optuna.distributions.IntDistribution(*r, log=True) for p, r in ranges.items()}))
    result = cli(*args)
    assert result.returncode == 0, (result.stdout + result.stderr)[-3000:]
    assert f"{name}: 12/12 done (2 pruned)" in result.stderr
    trials = study_of(target.url, name).get_trials()
    pruned = [t for t in trials if t.state == TrialState.PRUNED]
    assert len(pruned) == 2 and len(trials) == 12  # the budget counts PRUNED trials: no trial beyond 12
    for t in pruned:
        assert list(t.intermediate_values) == [0, 1] and t.user_attrs["series"]["epoch"] == [0, 1]
        assert t.user_attrs["cost"]["env_steps"] > 0 and "error" not in t.user_attrs
        assert (Path(f"{db}-artifacts") / t.user_attrs["trajectories_artifact"]).is_file()
    assert not list(Path(f"{db}-artifacts", "checkpoints").rglob("*.pt"))  # a pruned trial is over for good

    before = snapshot(study_of(target.url, name))
    assert cli(*args).returncode == 0  # done: COMPLETE and PRUNED trials fill the budget
    for other in ("hyperband", "none"):  # a study keeps its pruner, so it never mixes pruned and unpruned trials
        refused = cli(*[other if a == "median" else a for a in args], timeout=60)
        assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1, refused.stderr
        assert f"pruner: stored median, now {other}" in refused.stderr
    assert snapshot(study_of(target.url, name)) == before

    old = {k: v for k, v in study.user_attrs[PLAN_ATTR].items() if k != "pruner"}  # a plan stored before the field
    study.set_user_attr(PLAN_ATTR, old)
    assert StudyPlan.from_study(study).pruner == "none"


def _first_pruned_epoch(study: optuna.Study, distance: float, epochs: int) -> int | None:
    """A trial reporting `distance` at every epoch: the epoch it is pruned at, None if it completes."""
    trial = study.ask()
    for epoch in range(epochs):
        trial.report(distance, epoch)
        if trial.should_prune():
            study.tell(trial, state=TrialState.PRUNED)
            return epoch
    study.tell(trial, distance)
    return None


def test_the_pruners_settings_at_quick():
    definition = load("nowall")
    median, hyperband = (StudyPlan.create(definition, "tpe", "autotune", "quick", 40, 30, pruner=p).optuna_pruner()
                         for p in ("median", "hyperband"))
    epochs = make_config("quick").epochs
    study = optuna.create_study(pruner=median)
    assert [_first_pruned_epoch(study, 0.0, epochs) for _ in range(10)] == [None] * 10
    # 10 COMPLETE trials, then a third of quick's 50 epochs: a worse trial is pruned at epoch 16, not before.
    assert _first_pruned_epoch(study, 1.0, epochs) == 16
    study = optuna.create_study(study_name="hyperband", pruner=hyperband)
    assert {_first_pruned_epoch(study, 0.0, epochs) for _ in range(10)} == {None}
    # Its two brackets' first rungs: epoch 10 (a fifth of the epochs) and epoch 30.
    assert {_first_pruned_epoch(study, 1.0, epochs) for _ in range(10)} == {10, 30}


def test_a_trial_that_raises_is_failed_with_its_reason_and_the_worker_goes_on(tmp_path, monkeypatch):
    real_train = objective_module.train

    def nan_at_epoch_1(config, callback, *rest):
        def failing(stats):
            callback(stats)
            if stats.epoch == 1:
                raise NonFiniteLossError("epoch 1: the Q loss is nan")
        return real_train(config, failing, *rest)

    monkeypatch.setattr(objective_module, "train", nan_at_epoch_1)
    target = resolve("nowall", str(tmp_path / "nan.db"), None, None, must_exist=False)
    [name] = prepare_tpe(target, load("nowall"), ["fixed"], "smoke", budget=2, heartbeat_s=30)
    worker.work(target, [name], threads=1)  # returns: every trial failing ends the study
    trials = study_of(target.url, name).get_trials()
    assert [t.state for t in trials] == [TrialState.FAIL, TrialState.FAIL]  # the second ran after the first failed
    for t in trials:
        assert t.user_attrs["error"] == "NonFiniteLossError: epoch 1: the Q loss is nan"
        assert t.user_attrs["series"]["epoch"] == [0, 1] and list(t.intermediate_values) == [0, 1]


def test_processes_creating_a_new_db_at_once_all_succeed(tmp_path):
    # Workers, a dashboard and a report may open a DB whose schema another process is writing.
    code = ("import sys; from harness.storage import resolve; "
            "resolve(None, sys.argv[1], None, None, must_exist=False).open()")
    for round_ in range(3):
        db = tmp_path / f"fresh{round_}.db"
        openers = [subprocess.Popen([sys.executable, "-c", code, str(db)], cwd=ROOT, stderr=subprocess.PIPE, text=True)
                   for _ in range(4)]
        errors = [p.communicate()[1] for p in openers]
        assert all(p.returncode == 0 for p in openers), [e.strip().splitlines()[-1:] for e in errors if e.strip()]
