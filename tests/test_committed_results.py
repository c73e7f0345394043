"""results/quick/, as committed: `make report` on a fresh clone redraws it from the committed DBs alone.
(results/quick-v2 and results/quick-v1 are kept as their reports were written: their runs are at earlier quick
profiles, whose scales today's profile no longer holds.)

REPORT.md carries every number the figures and tables show, so the text it is rewritten with must be
the committed one, less the line that dates it; the figures must be the same files. (The figures' bytes
are left out: they change with matplotlib's and FreeType's versions, not with the data.)
"""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path("results/quick")
BEFORE = Path("results/quick-v2")
"""the reproduction before quick's profile changed, whose claims the report sets beside today's (`make reproduce
PROFILE=quick BEFORE='results/quick-v2/*.db'`)"""


def _undated(report: Path) -> list[str]:
    return [line for line in report.read_text().splitlines() if not line.startswith("Written by")]


@pytest.mark.skipif(not (ROOT / RESULTS / "REPORT.md").exists(), reason="no committed results/quick")
def test_make_report_rewrites_the_committed_report_from_the_committed_dbs(tmp_path):
    dbs, before = ([str(p.relative_to(ROOT)) for p in sorted((ROOT / folder).glob("*.db"))]
                   for folder in (RESULTS, BEFORE))
    result = subprocess.run([sys.executable, "-m", "reports", "--profile", "quick", "--out", str(tmp_path),
                             "--db", *dbs, *(["--before", *before] if before else [])], cwd=ROOT,
                            capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr[-2000:]
    assert _undated(tmp_path / "REPORT.md") == _undated(ROOT / RESULTS / "REPORT.md")
    assert sorted(p.name for p in (tmp_path / "figures").iterdir()) == \
        sorted(p.name for p in (ROOT / RESULTS / "figures").iterdir())
