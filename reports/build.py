"""`python -m reports`: the claims, then every figure and table of reports.figures, into figures/ and REPORT.md;
a figure whose data is missing becomes a note saying what is missing and which command makes it."""

from __future__ import annotations

import re
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import optuna

from harness.definition import count_scale
from harness.records import Catalog, open_catalog
from harness.storage import check_writable, local_dbs, shown_url
from reports.claims.section import claims_section
from reports.figures import FIGURES
from reports.markdown import FORMATS, Section


def build(dbs: list[str], profile: str, out: Path, urls: list[str] = (), before: list[str] = ()) -> list[Section]:
    """Writes out/figures/* and out/REPORT.md from SQLite files `dbs` and storage URLs `urls` (and, beside the
    claims, those of an earlier reproduction's DBs `before`); the sections written. ValueError, with nothing
    written, if there is no DB, none given can be read, or `out` cannot be written."""
    if not (dbs or urls):
        raise ValueError("no study DB: none given (--db, --storage) and no *.db in the current folder")
    check_writable(out, "--out")
    catalog = open_catalog(dbs, urls)
    if not catalog.read:
        raise ValueError(f"no DB could be read: {catalog.problems[0]}".replace("`", ""))
    if profile not in catalog.profiles:
        held = ", ".join(catalog.profiles) or "none"
        raise ValueError(f"the DBs hold no study at profile {profile}; their profiles: {held} (pass --profile)")
    earlier = open_catalog(list(before)) if before else None
    if earlier is not None and profile not in earlier.profiles:
        why = earlier.problems[0] if not earlier.read else f"they hold no study at profile {profile}"
        raise ValueError(f"--before: {why}".replace("`", ""))
    (out / "figures").mkdir(parents=True, exist_ok=True)
    # A figure not drawn this time must not linger from an earlier run. The earlier REPORT.md links
    # every file that run wrote; anything else in figures/ is the user's.
    report_md = out / "REPORT.md"
    for link in re.findall(rf"\]\((figures/[^)/]+\.(?:{'|'.join(FORMATS)}))\)", report_md.read_text()) \
            if report_md.exists() else []:
        (out / link).unlink(missing_ok=True)
    sections = claims_section(catalog, profile, out, earlier) + [s for make in FIGURES
                                                                 for s in make(catalog, profile, out)]
    report_md.write_text(_header(catalog, profile) + "".join(
        f"\n## {s.title}\n\n{s.text}\n" for s in sections))
    return sections


def _header(catalog: Catalog, profile: str) -> str:
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = ["# rig-autotune: report", "",
             f"Written by `python -m reports` (`make report`) on {stamp}, at profile **{profile}**, from the "
             f"study DBs below and nothing else. Curves and tables are the mean ± one standard deviation over runs "
             f"(ddof 1); "
             f"epochs count from 0; N_e, N_b, N_θ in figures are the profile's (× {count_scale(profile):.3g} of the "
             f"paper's), in tables of Optuna's choices the paper's.", ""]
    for db in catalog.read:
        names = [s.name for s in catalog.studies if s.db == db]
        lines.append(f"- `{db}`: {', '.join(f'`{n}`' for n in names) or 'no studies'}")
    lines += [f"- **Problem:** {p}" for p in catalog.problems]
    others = [p for p in catalog.profiles if p != profile]
    if others:
        lines += ["", f"The DBs also hold studies at profile(s) {', '.join(others)}: "
                      f"`make report PROFILE={others[0]}` reports those."]
    return "\n".join(lines) + "\n"


def main(args) -> None:
    """The report that `python -m reports` asks for, its arguments parsed (reports.__main__); ValueError
    with one line when it cannot be written."""
    urls = args.storage or []
    dbs = list(args.db or []) if args.db is not None or urls else list(map(str, local_dbs()))
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    start = time.perf_counter()
    sections = build(dbs, args.profile, args.out, urls, args.before)
    drawn = sum(len(s.files) for s in sections)
    notes = sum("**Not drawn:**" in s.text for s in sections)
    read = ", ".join([*dbs, *map(shown_url, urls)])
    print(f"wrote {args.out / 'REPORT.md'} and {drawn} figure files ({notes} sections are notes) from {read} "
          f"in {time.perf_counter() - start:.1f} s", file=sys.stderr)
