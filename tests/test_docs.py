"""README.md and docs/*.md: every `make` target and `rig-autotune` subcommand they name exists, every
relative link resolves inside the repo (and its #anchor to a heading of the page it names), and the
README's quickstart, read out of its fenced block, runs from an empty folder as the README says."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rig_autotune.cli import SUBCOMMANDS

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCED = re.compile(r"^```[^\n]*\n(.*?)^```", re.M | re.S)


def make_targets() -> set[str]:
    """The Makefile's targets: names before a `:` that is not `:=`, but .PHONY and file targets ($(VENV)/...)."""
    targets = set()
    for line in (ROOT / "Makefile").read_text().splitlines():
        rule = re.match(r"([A-Za-z][^\s=:]*(?:[ \t]+[A-Za-z][^\s=:]*)*)[ \t]*:(?!=)", line)
        if rule:
            targets.update(rule.group(1).split())
    return targets


def subcommands() -> set[str]:
    """`rig-autotune`'s subcommands: SUBCOMMANDS are `_add_<name>` (rig_autotune/cli.py's convention)."""
    return {add.__name__.removeprefix("_add_") for add in SUBCOMMANDS}


def code(text: str) -> list[str]:
    """The fenced blocks and inline code spans of a page: where it names commands."""
    return FENCED.findall(text) + re.findall(r"`([^`\n]+)`", FENCED.sub("", text))


def words_after(command: str, snippet: str):
    """For each use of `command` (or a path ending in it) in `snippet`, the words after it up to a shell
    separator or a comment."""
    for piece in re.split(r"[;&|#\n()]", snippet):
        words = piece.split()
        for i, word in enumerate(words):
            if word == command or word.endswith(f"/{command}"):
                yield words[i + 1:]


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation but hyphens dropped, spaces as hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(text: str) -> set[str]:
    found, seen = set(), {}
    for heading in re.findall(r"^#+ (.+)$", FENCED.sub("", text), re.M):
        base = slug(heading)
        found.add(base if base not in seen else f"{base}-{seen[base]}")
        seen[base] = seen.get(base, 0) + 1
    return found


def problems(page: Path, text: str) -> list[str]:
    """What on `page` (its text `text`) names a make target or subcommand that does not exist, or links
    to a path outside the repo, a missing file or a missing heading."""
    found, targets, commands = [], make_targets(), subcommands()
    for snippet in code(text):
        for words in words_after("make", snippet):
            found += [f"make target {w!r}" for w in words if re.fullmatch(r"[a-z][a-z0-9-]*", w) and w not in targets]
        for words in words_after("rig-autotune", snippet):
            if words and re.fullmatch(r"[a-z][a-z-]*", words[0]) and words[0] not in commands:
                found.append(f"rig-autotune subcommand {words[0]!r}")
    prose = re.sub(r"`[^`\n]+`", "", FENCED.sub("", text))
    for link in re.findall(r"\]\(([^)\s]+)\)", prose):
        if re.match(r"[a-z]+:", link):  # https:, mailto:
            continue
        path, _, anchor = link.partition("#")
        target = (page.parent / path).resolve()
        if not target.is_relative_to(ROOT):
            found.append(f"link {link} leaves the repo")
        elif path and not target.exists():
            found.append(f"link {link}: no such file")
        elif anchor and (path == "" or target.suffix == ".md") and \
                anchor not in anchors(target.read_text() if path else text):
            found.append(f"link {link}: no such heading")
    return found


def test_the_makefile_and_the_cli_are_read_right():
    assert {"venv", "test", "study", "worker", "confirm", "sensitivity", "dashboard", "report", "reproduce",
            "pbt"} <= make_targets()
    assert not {".PHONY", "PROFILE", "WHERE", "$(VENV)/.installed"} & make_targets()
    assert subcommands() == {"train", "enjoy", "calibrate", "study", "worker", "confirm", "sensitivity", "pbt",
                             "dashboard", "report"}


def test_the_check_finds_a_misnamed_target_or_subcommand_and_a_broken_link():
    page = ROOT / "docs" / "example.md"
    text = ("Run `make studdy ENV=push` after `make venv`, then\n\n```bash\nrig-autotune stduy --env push  # typo\n"
            "rig-autotune study --help\n```\n\nSee [the method](method.md), [its rule](method.md#the-auto-tune-rule), "
            "[gone](nosuch.md), [no heading](method.md#no-such-heading), [outside](../../etc/hostname), "
            "[a site](https://optuna.org) and [here](#top).\n\n# Top\n")
    assert sorted(problems(page, text)) == ["link ../../etc/hostname leaves the repo",
                                            "link method.md#no-such-heading: no such heading",
                                            "link nosuch.md: no such file", "make target 'studdy'",
                                            "rig-autotune subcommand 'stduy'"]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_command_and_link_of_a_page_exists(page):
    assert problems(page, page.read_text()) == []


def test_the_readme_is_a_landing_page_that_links_every_page():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150
    assert all(f"(docs/{page.name}" in readme for page in PAGES[1:])


def quickstart() -> list[str]:
    """The commands of the README's quickstart: its section's first bash block, line by line."""
    section = (ROOT / "README.md").read_text().split("\n## Quickstart", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    return [line.split("#")[0].strip() for line in block.splitlines() if line.split("#")[0].strip()]


def repo_files() -> dict[str, tuple[int, int]]:
    """Every file of the repo with its size and mtime, but git's, the venv's and Python's caches, and the side
    files SQLite makes beside results/'s DBs while another test of the suite reads them."""
    files = {}
    for folder, subfolders, names in os.walk(ROOT):
        subfolders[:] = [s for s in subfolders if s not in (".git", ".venv", "__pycache__", ".pytest_cache")]
        for name in names:
            if folder.startswith(str(ROOT / "results")) and name.endswith((".db-wal", ".db-shm", ".db-lock")):
                continue
            stat = os.stat(os.path.join(folder, name))
            files[os.path.relpath(os.path.join(folder, name), ROOT)] = (stat.st_size, stat.st_mtime_ns)
    return files


def test_the_quickstart_runs_from_an_empty_folder_and_writes_only_there(tmp_path):
    """What a newcomer does first: each command exits 0, writes only under the folder it runs in, and
    prints to a log no progress bar's cursor moves and no number longer than 4 significant digits."""
    commands = quickstart()
    assert [c.split()[:2] for c in commands] == [["rig-autotune", "train"], ["rig-autotune", "study"],
                                                 ["rig-autotune", "report"]]
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
           "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    before = repo_files()
    for command in commands:
        result = subprocess.run(command, shell=True, cwd=tmp_path, env=env, capture_output=True, text=True,
                                timeout=900)
        output = result.stdout + result.stderr
        assert result.returncode == 0, (command, output[-2000:])
        assert "\x1b[" not in output and "\r" not in output, (command, output[-2000:])
        assert not [n for n in re.findall(r"\d+\.\d+", output) if len(n.replace(".", "").lstrip("0")) > 4], \
            (command, output[-2000:])
    assert repo_files() == before
    assert {"runs", "nowall.db", "nowall.db-artifacts", "REPORT.md", "figures"} <= {p.name for p in tmp_path.iterdir()}
    assert (tmp_path / "runs" / "first" / "epochs.csv").exists()
