"""An exception as one line, for the one-line refusals of every command; apart from torch, so that what checks an
env or a user's module before a run (rig.envs) need not load it."""


def one_line(error: BaseException) -> str:
    """The error's type and the first line of its message."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    return f"{type(error).__name__}: {lines[0]}" if lines else type(error).__name__
