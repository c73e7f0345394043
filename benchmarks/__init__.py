"""`make bench`: throughput figures measured side by side in one run (never asserted by tests)."""
