"""`python -m reports`: its command line, read before the report's libraries load (Optuna, matplotlib and
torch take seconds), so that `--help` and a bad argument are answered at once; reports.build makes the report."""

import os
from pathlib import Path

from harness.args import STORAGE_VAR, OneLineParser, fail
from harness.helptext import add_profile

parser = OneLineParser(prog="python -m reports",
                       description="Every figure and table from the study DBs, into OUT/figures/ and OUT/REPORT.md.")
parser.add_argument("--db", nargs="*", help="study DBs (SQLite files; default: *.db in the current folder unless "
                                             "--storage)")
parser.add_argument("--storage", nargs="*", default=[url for url in [os.environ.get(STORAGE_VAR)] if url],
                    help=f"storage URLs, e.g. postgresql://user:pw@host/db (default: the environment variable "
                         f"{STORAGE_VAR} if set)")
add_profile(parser, "the profile whose studies are reported")
parser.add_argument("--before", nargs="*", default=[],
                    help="the DBs of an earlier reproduction at the same profile's name (e.g. results/quick-v1/*.db, "
                         "before the profile changed): REPORT.md then sets their claims beside these, with what "
                         "changed in the profile")
parser.add_argument("--out", type=Path, default=Path("."),
                    help="writes OUT/REPORT.md and OUT/figures/ (default: the current folder, beside its DBs, as "
                         "results/PROFILE/ holds them)")
args = parser.parse_args()

from reports import build  # noqa: E402  (after the arguments: see above)

try:
    build.main(args)
except ValueError as error:
    fail(str(error), prog=parser.prog)
