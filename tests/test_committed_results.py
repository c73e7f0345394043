"""results/quick/, as committed: `make report` on a fresh clone redraws it from the committed DBs alone.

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


def _undated(report: Path) -> list[str]:
    return [line for line in report.read_text().splitlines() if not line.startswith("Written by")]


@pytest.mark.skipif(not (ROOT / RESULTS / "REPORT.md").exists(), reason="no committed results/quick")
def test_make_report_rewrites_the_committed_report_from_the_committed_dbs(tmp_path):
    dbs = sorted(str(p.relative_to(ROOT)) for p in (ROOT / RESULTS).glob("*.db"))
    result = subprocess.run([sys.executable, "-m", "reports", "--profile", "quick", "--out", str(tmp_path),
                             "--db", *dbs], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr[-2000:]
    assert _undated(tmp_path / "REPORT.md") == _undated(ROOT / RESULTS / "REPORT.md")
    assert sorted(p.name for p in (tmp_path / "figures").iterdir()) == \
        sorted(p.name for p in (ROOT / RESULTS / "figures").iterdir())
