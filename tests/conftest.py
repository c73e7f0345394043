"""Suite-wide: torch's threads in each pytest-xdist worker, and the order in which the workers get the test files
(`make test`: `-n auto --dist loadfile`)."""

import os

from harness.launch import THREAD_VARS, default_threads

# Before any test imports torch, and inherited by the commands the tests start: torch's default of a thread per
# core in each of `-n auto`'s workers oversubscribes the cores, and OpenMP's waiting threads burn CPU (measured
# alone on 2 cores under -n 2: test_harness_faults, calibrate, pretrain_cache, harness_curricula and trainer took
# 241 s and 436 CPU-s so, 199 s and 360 CPU-s with a thread each). A study's workers still get theirs from the
# harness, which sets these for each.
if "PYTEST_XDIST_WORKER" in os.environ:  # a worker of `-n`, not the process that hands out the files
    for _var in THREAD_VARS:
        os.environ.setdefault(_var, str(default_threads(int(os.environ["PYTEST_XDIST_WORKER_COUNT"]))))

LONGEST_FIRST = ("test_harness.py", "test_learning.py", "test_reports.py", "test_pbt.py", "test_harness_faults.py",
                 "test_reproduce.py")
"""the files that take minutes on 2 cores (`--durations`), longest first: the workers start on them at once, so the
run does not end with one core on a long file while the other idles"""


def pytest_collection_modifyitems(items):
    def rank(item):
        name = item.path.name
        return LONGEST_FIRST.index(name) if name in LONGEST_FIRST else len(LONGEST_FIRST)

    items.sort(key=rank)  # stable: each file's tests keep their order
