"""Which code a run used: the git commit of this checkout and whether it has uncommitted
changes. One place asks git; every stored run, MLflow tag and notebook uses it."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

#: The checkout of this package.
CHECKOUT = Path(__file__).resolve().parent
#: What a run's numbers depend on (git pathspecs); other uncommitted changes (docs, tests, the
#: stored reference results) do not mark it dirty in :func:`short_commit`.
CODE_PATHS = ("growsnn_torch", "sim", "reproduce", ":(exclude)reproduce/reference")


def git(*args: str, folder: str | os.PathLike[str] | None = None) -> str | None:
    """The stripped output of ``git ARGS`` in ``folder`` (default: this checkout), or None
    when git is missing, fails or this is not a git checkout."""
    try:
        out = subprocess.run(
            ["git", *args],
            cwd=folder or CHECKOUT,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def git_commit(folder: str | os.PathLike[str] | None = None, short: bool = False) -> str:
    """``git rev-parse [--short] HEAD`` of the code's checkout, or "unknown" outside git."""
    return git("rev-parse", *(["--short"] if short else []), "HEAD", folder=folder) or "unknown"


def git_dirty(folder: str | os.PathLike[str] | None = None, paths: tuple[str, ...] = ()) -> str:
    """ "true" if tracked files (under ``paths``, default all) have uncommitted changes,
    "false", or "unknown" outside git."""
    status = git(
        "status", "--porcelain", "--untracked-files=no", *(["--", *paths] if paths else []),
        folder=folder,
    )  # fmt: skip
    if status is None:
        return "unknown"
    return "true" if status else "false"


def short_commit() -> str:
    """The short commit of this checkout, ``-dirty`` appended when tracked files of the code
    (:data:`CODE_PATHS`) have uncommitted changes; "unknown" outside git."""
    head = git_commit(CHECKOUT.parent, short=True)
    dirty = git_dirty(CHECKOUT.parent, CODE_PATHS)
    if head == "unknown" or dirty == "unknown":
        return "unknown"
    return f"{head}-dirty" if dirty == "true" else head


__all__ = ["CODE_PATHS", "git", "git_commit", "git_dirty", "short_commit"]
