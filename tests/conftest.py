"""Suite-wide: the order in which pytest-xdist hands out the test files (`make test`: `-n auto --dist loadfile`)."""

LONGEST_FIRST = ("test_harness.py", "test_learning.py", "test_reports.py", "test_pbt.py", "test_harness_faults.py",
                 "test_reproduce.py")
"""the files that take minutes on 2 cores (`--durations`), longest first: the workers start on them at once, so the
run does not end with one core on a long file while the other idles"""


def pytest_collection_modifyitems(items):
    def rank(item):
        name = item.path.name
        return LONGEST_FIRST.index(name) if name in LONGEST_FIRST else len(LONGEST_FIRST)

    items.sort(key=rank)  # stable: each file's tests keep their order
