"""Claim C7's one xi for every env: the rule (harness.common_xi) and its leave-one-env-out check on synthetic stored
TPE studies whose curves have known minima, the confirmation's common-xi runs (harness.prepare, rig-autotune confirm
--common-xi-from, one real smoke run), and the claim on a synthetic DB of the attributes the harness stores."""

from __future__ import annotations

import numpy as np
import optuna
import pytest
from optuna.trial import TrialState

from harness.common_xi import common_xi, leave_one_out, stored_common_xi, stored_curves
from harness.definition import COMMON_XI, GIVEN, OPTUNA_BEST
from harness.plan import PLAN_ATTR, StudyPlan, study_name
from harness.prepare import prepare_confirm
from harness.records import PAPER_ENVS, open_catalog
from harness.storage import resolve
from reports.claims import INCONCLUSIVE, NO_DATA, PARTLY, ClaimsTable, gather_claims
from reports.claims.section import claims_markdown
from reports.figures.selected import XiEdge, gather_selected, selected_markdown
from rig.envs import CURRICULA
from studies import load
from studyrun import add_sensitivity_study, add_tpe_study, cli, snapshot, sqlite_url, study_of

PROFILE = "smoke"
MINIMA = {"push": (0.5, 40.0), "multipush": (2.0, 5.0), "nowall": (1.0, 10.0), "multiwall": (1.0, 10.0)}
"""per env, where its curve is lowest and the distance there: the mean of log xi's minima is log 1, and the env of
the largest distances has its minimum at 0.5, where a rule that did not normalise would be drawn"""
SEEDS = tuple(range(1000, 1010))
WOBBLE = np.array([1.0, -1.0] * 5)

optuna.logging.set_verbosity(optuna.logging.WARNING)


def distance(env: str, xi: float) -> float:
    """An exact quadratic in log xi: the regret at xi is (log xi - log minimum)^2."""
    minimum, best = MINIMA[env]
    return best * (1 + np.log(xi / minimum) ** 2)


def add_searches(url: str, envs=PAPER_ENVS, trials: int = 12) -> None:
    """Each env's finished TPE study over xi, trials at log-uniform xi (as TPE samples them) on its exact curve."""
    xis = np.geomspace(0.1, 2.0, trials)
    for env in envs:
        add_tpe_study(url, env, "autotune", PROFILE, [({"xi": float(x)}, distance(env, x)) for x in xis])


@pytest.fixture
def searched(tmp_path):
    db = tmp_path / "searches.db"
    add_searches(sqlite_url(db))
    return db


def test_the_rule_finds_the_known_common_minimum_and_the_leave_one_out_regrets(searched):
    curves = stored_curves(open_catalog([str(searched)]), PROFILE)
    assert [c.env for c in curves] == list(PAPER_ENVS) and all(len(c.xi) == 12 for c in curves)
    for curve in curves:  # each curve's own lowest point, found on the grid
        assert curve.lowest[0] == pytest.approx(MINIMA[curve.env][0], rel=0.01)
        assert curve.lowest[1] == pytest.approx(MINIMA[curve.env][1], rel=1e-4)
    xi = common_xi(curves)
    # normalised, every env weighs alike: log xi's minima average to log 1 (unnormalised, push's 40 would pull to 0.5)
    assert xi == pytest.approx(1.0, rel=0.01) and xi == stored_common_xi([str(searched)], PROFILE)
    assert curves[0].regret(xi) == pytest.approx(np.log(2) ** 2, rel=0.02)
    transfers = {t.env: t for t in leave_one_out(curves)}
    # push left out: the others' minima 2, 1, 1 give 2^(1/3), where push's regret is (log(2^(1/3) / 0.5))^2
    assert transfers["push"].xi == pytest.approx(2 ** (1 / 3), rel=0.01)
    assert transfers["push"].regret == pytest.approx(np.log(transfers["push"].xi / 0.5) ** 2, rel=1e-4)
    assert transfers["push"].regret == pytest.approx(np.log(2 ** (1 / 3) / 0.5) ** 2, rel=0.02)
    assert transfers["multipush"].xi == pytest.approx(2 ** (-1 / 3), rel=0.01)
    assert transfers["nowall"].xi == transfers["multiwall"].xi == pytest.approx(1.0, rel=0.01)


def test_the_rule_needs_every_e2_envs_finished_search(tmp_path):
    db = tmp_path / "part.db"
    add_searches(sqlite_url(db), envs=("push", "nowall", "multiwall"))
    add_tpe_study(sqlite_url(db), "multipush", "autotune", PROFILE, [({"xi": 1.0}, 5.0)], budget=4)
    with pytest.raises(ValueError, match=r"missing: `multipush-autotune-smoke` \(1 of 4 trials done\)"):
        stored_common_xi([str(db)], PROFILE)
    with pytest.raises(ValueError, match="missing: `push-autotune-smoke`.*nowall.db` was not read: database"):
        stored_common_xi([str(tmp_path / "nowall.db")], PROFILE)


def test_the_confirmation_gains_the_common_xi_runs_also_where_it_ran_before(searched):
    url, target = sqlite_url(searched), resolve(None, str(searched), None, None, must_exist=True)
    add_tpe_study(url, "nowall", "fixed", PROFILE, [({"N_e": 300, "N_b": 30000, "N_theta": 300}, 9.0)])
    name = prepare_confirm(target, load("nowall"), PROFILE, 2, 30)  # before the common xi: five methods
    before = snapshot(study_of(url, name))[1]
    xi = stored_common_xi([str(searched)], PROFILE)
    assert prepare_confirm(target, load("nowall"), PROFILE, 2, 30, common_xi=xi) == name
    study = study_of(url, name)
    assert study.user_attrs[PLAN_ATTR]["budget"] == 12 and snapshot(study)[1][:10] == before
    added = study.get_trials()[10:]
    assert [(t.user_attrs["method"], t.user_attrs["mode"], t.user_attrs["seed"], t.state) for t in added] == \
        [(COMMON_XI, "autotune", seed, TrialState.WAITING) for seed in (1000, 1001)]
    assert all(t.system_attrs["fixed_params"] == {"xi": xi} for t in added)
    with pytest.raises(ValueError, match=f"already ran common-xi with {{'xi': {xi}}}, but it would now run {{'xi': 1.5}}"):
        prepare_confirm(target, load("nowall"), PROFILE, 2, 30, common_xi=1.5)
    # a curriculum compares it with the paper's given xi
    curriculum = prepare_confirm(target, load("nav-curriculum"), PROFILE, 1, 30, common_xi=xi)
    assert [t.user_attrs["method"] for t in study_of(url, curriculum).get_trials()] == [*GIVEN.values(), COMMON_XI]


def test_confirm_common_xi_from_runs_the_common_xi_or_refuses_in_one_line(searched, tmp_path):
    url = sqlite_url(searched)
    add_tpe_study(url, "nowall", "fixed", PROFILE, [({"N_e": 300, "N_b": 30000, "N_theta": 300}, 9.0)])
    args = ["confirm", "--env", "nowall", "--profile", PROFILE, "--seeds", 1, "--methods", COMMON_XI, "--workers", 1,
            "--db", searched]
    part = tmp_path / "part.db"
    add_searches(sqlite_url(part), envs=("nowall",))
    refused = cli(*args, "--common-xi-from", part, timeout=120)
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1, refused.stderr
    assert "missing: `push-autotune-smoke`, `multipush-autotune-smoke`, `multiwall-autotune-smoke`" in refused.stderr
    assert study_name("nowall", "confirm", PROFILE) not in optuna.get_all_study_names(url)
    result = cli(*args, "--common-xi-from", searched)
    assert result.returncode == 0, result.stderr[-3000:]
    [run] = study_of(url, study_name("nowall", "confirm", PROFILE)).get_trials()
    xi = stored_common_xi([str(searched)], PROFILE)
    assert run.state == TrialState.COMPLETE and run.user_attrs["method"] == COMMON_XI
    assert run.user_attrs["config"]["xi"] == run.params["xi"] == xi and run.user_attrs["seed"] == 1000
    assert f"claim C7's rule): {xi:.4g}" in result.stderr


def _confirm_study(url: str, env: str, reference: str, offset: float, spread: float, xi: float) -> None:
    """env's confirmation: the reference's runs (at xi 0.608) and those of the common xi `xi`, `offset` worse
    (± spread)."""
    study = optuna.create_study(study_name=study_name(env, "confirm", PROFILE), storage=url)
    study.set_user_attr(PLAN_ATTR, StudyPlan.create(load(env), "confirm", None, PROFILE, 2 * len(SEEDS), 30).to_attr())
    params = {reference: 0.608, COMMON_XI: xi}
    for i, seed in enumerate(SEEDS):
        base = 10.0 + i / 5  # the seeds' shared effect, which pairing removes
        for method, value in ((reference, base), (COMMON_XI, base + offset + spread * WOBBLE[i])):
            study.add_trial(optuna.trial.create_trial(
                value=value, params={"xi": params[method]},
                distributions={"xi": optuna.distributions.FloatDistribution(0.1, 2.0, log=True)},
                user_attrs={"method": method, "mode": "autotune", "seed": seed}))


def test_claim_c7_names_the_common_xi_and_decides_each_env_by_c3s_rule(searched):
    url = sqlite_url(searched)
    catalog = open_catalog([str(searched)])
    [claim] = [c for c in gather_claims(catalog, PROFILE).claims if c.id == "C7"]
    # the TPE studies alone: the common xi and the transfers, no case yet
    # the grid's point nearest 1 is 0.997, where push's and multipush's regrets are log(2)^2 = 48% apart from it
    assert claim.verdict == NO_DATA and claim.evidence[0] == \
        "common ξ 0.997, each env's regret there: push 47.6%, multipush 48.5%, nowall 0.0%, multiwall 0.0%"
    assert claim.evidence[1] == ("leave one env out, its regret at the other three's ξ: push 85.0% (ξ 1.26); "
                                 "multipush 84.9% (ξ 0.796); nowall 0.0% (ξ 0.997); multiwall 0.0% (ξ 0.997)")
    assert "no common-xi confirmation runs beside the reference's in push, multipush, nowall, multiwall, " \
           "nav-curriculum, robot-curriculum" in claim.missing
    # equivalent on push and nowall, whose E5 baselines are 3 worse (beyond the margin), 3 worse on multiwall,
    # noise on multipush; nav-curriculum within the margin, but with no E5 study to hold it against
    xi = stored_common_xi([str(searched)], PROFILE)
    for env, offset, spread in (("push", 0.0, 0.05), ("nowall", 0.1, 0.05), ("multiwall", 3.0, 0.05),
                                ("multipush", 0.0, 5.0)):
        _confirm_study(url, env, OPTUNA_BEST["autotune"], offset, spread, xi)
        add_sensitivity_study(url, env, PROFILE, 3.0, SEEDS)
    _confirm_study(url, "nav-curriculum", GIVEN["autotune"], 0.0, 0.05, xi)
    table = gather_claims(open_catalog([str(searched)]), PROFILE)
    [claim] = [c for c in table.claims if c.id == "C7"]
    assert claim.verdict == PARTLY
    cases = {line.split(":")[0]: line for line in claim.evidence[2:]}
    assert list(cases) == ["✓ push", "? multipush", "✓ nowall", "✗ multiwall", "? nav-curriculum"]
    assert cases["✓ push"].startswith("✓ push: common ξ 10.90 ± 0.60 (n=10), best ξ")  # it ran the rule's xi
    # C3's rule: within ± 10% of the reference's mean, though the t test too tells the 0.1 from 0
    assert cases["✓ nowall"].endswith(
        "best ξ 0.608 10.90 ± 0.61 (n=10); paired difference +0.10 (SE 0.02), n=10, margin ± 1.09, equivalent from "
        "± 0.13; E5's smallest effect limited-exploration +3.00, above the margin: TOST p < 0.001, t test p < 0.001")
    assert "the paper's ξ 0.608" in cases["? nav-curriculum"] and "(not counted)" in cases["? nav-curriculum"]
    assert "robot-curriculum" in claim.missing and "nav-curriculum," not in claim.missing
    assert "multiwall: the common ξ worse by 3.00, more than the seeds' noise" in claim.reason
    row = claims_markdown(ClaimsTable(PROFILE, (claim,)))
    assert "| C7 | **Beyond the paper.** One ξ serves every env" in row and "on the data so far" in row


def test_a_confirmation_of_another_xi_is_named_in_its_case(searched):
    url = sqlite_url(searched)
    _confirm_study(url, "push", OPTUNA_BEST["autotune"], 0.0, 5.0, xi=1.5)  # as if run before the searches grew
    [claim] = [c for c in gather_claims(open_catalog([str(searched)]), PROFILE).claims if c.id == "C7"]
    assert claim.verdict == INCONCLUSIVE and "? push: common ξ (its confirmation ran ξ 1.5) " in claim.evidence[2]
    assert f"reference's in multipush, nowall, multiwall, {', '.join(CURRICULA)}: `make reproduce" in claim.missing


def test_the_selected_values_say_where_a_best_xi_sits_at_the_edge_of_its_range(tmp_path):
    url = sqlite_url(tmp_path / "edge.db")
    xis = np.geomspace(0.1, 2.0, 12)
    add_tpe_study(url, "push", "autotune", PROFILE, [({"xi": float(x)}, distance("push", x)) for x in xis])
    # nowall's distance still falls at the top of the range: its best, and its curve's lowest, are at 2
    add_tpe_study(url, "nowall", "autotune", PROFILE, [({"xi": float(x)}, 10 - np.log(x)) for x in xis])
    # multiwall's single trials are best near the top (1.9, in the outer 5%), its smoothed curve inside
    add_tpe_study(url, "multiwall", "autotune", PROFILE,
                  [({"xi": float(x)}, distance("multiwall", x)) for x in xis] + [({"xi": 1.9}, 1.0)])
    table = gather_selected(open_catalog([str(tmp_path / "edge.db")]), PROFILE)
    nowall, multiwall = table.edges
    assert nowall == XiEdge("nowall", (0.1, 2.0), 2.0, 2.0, 2.0)
    assert (multiwall.env, multiwall.best, multiwall.bound) == ("multiwall", 1.9, 2.0)
    assert 1.0 < multiwall.smoothed < 1.5  # pulled up from 1 by the lucky trial, still inside the range
    text = selected_markdown(table)
    assert "- nowall: best ξ 2.000 in [0.1, 2], at its top; the smoothed curve is lowest at ξ 2." in text
    assert "push:" not in text and "a study definition can widen it (docs/studies.md" in text
