"""REPORT.md's first sections: the claims, and with `--before` an earlier reproduction's claims beside them."""

from __future__ import annotations

from pathlib import Path

from harness.records import Catalog
from reports.claims import ALPHA, NO_DATA, Claim, ClaimsTable, gather_claims
from reports.claims.change import ClaimsChange, gather_claims_change
from reports.figures.regime import AT_BOUND
from reports.markdown import Section, percent


def _so_far(claim: Claim) -> str:
    """What a verdict says where its claim's data is partly missing."""
    return " on the data so far" if claim.missing and claim.evidence and claim.verdict != NO_DATA else ""


def claims_markdown(table: ClaimsTable) -> str:
    lines = [f"Each claim of the paper against this profile's runs ({table.profile}), and C7, beyond the paper, which "
             f"asks whether one ξ serves every env. Each case is a test that tells "
             f"an effect from the seeds' noise: ✓ the claim holds, ✗ it is refuted, ? neither is shown at p < "
             f"{ALPHA:g} (p Holm-adjusted over the claim's cases; 'SE': standard error over the seeds). A claim "
             f"that does not reproduce is a finding about the method at this scale, reported as measured.", "",
             "| claim | the paper | our numbers | verdict |", "| --- | --- | --- | --- |"]
    for c in table.claims:
        numbers = "<br>".join(c.evidence) or "–"
        verdict = f"**{c.verdict}**" + _so_far(c) + "." + \
            (f" Why: {c.reason}." if c.reason else "") + (f" **{c.bounds}.**" if c.bounds else "") + \
            f" Rule: {c.rule}. Units: {c.units}." + (f" Missing: {c.missing}" if c.missing else "")
        lines.append(f"| {c.id} | {c.paper} | {numbers} | {verdict} |")
    return "\n".join(lines)


def claims_change_markdown(change: ClaimsChange, dbs: list[str]) -> str:
    fields = "; ".join(f"`{name}` {before} → {now}" for name, before, now in change.changed) or \
        "none of its fields (the runs' own seeds, counts and ξ aside)"
    lines = [f"The claims of an earlier reproduction at profile {change.profile} (`--before`: "
             f"{', '.join(f'`{db}`' for db in dbs)}) beside this one's, decided by the rules above. What changed in "
             f"the profile between the two, as their runs recorded it: {fields}. A verdict whose auto-tuned runs sat "
             f"at a bound in more than {AT_BOUND:.0%} of their epochs compared the bounds, not the method.", "",
             "| claim | before | now |", "| --- | --- | --- |"]
    for before, now in change.rows:
        cells = [c.verdict + _so_far(c) +
                 (f". {c.bounds}" if c.bounds else "") for c in (before, now)]
        lines.append(f"| {now.id} | {cells[0]} | {cells[1]} |")
    lines += ["", "| env | auto-tuning's epochs with N_e at a bound: before | now |", "| --- | --- | --- |"]
    lines += [f"| {env} | {percent(before)} | {percent(now)} |" for env, before, now in change.shares]
    return "\n".join(lines)


def claims_section(catalog: Catalog, profile: str, out: Path, before: Catalog | None = None) -> list[Section]:
    """The claims; with `before` (an earlier reproduction's DBs) also its claims beside these."""
    now = gather_claims(catalog, profile)
    sections = [Section("The paper's claims", claims_markdown(now))]
    if before is not None:
        change = gather_claims_change(before, catalog, profile, now)
        sections.append(Section("The claims before and after a change of the profile (beyond the paper)",
                                claims_change_markdown(change, list(before.read))))
    return sections
