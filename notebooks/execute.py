"""Re-execute the ablation notebooks at their saved size, in place, and stamp the commit.

    python notebooks/execute.py                      # all four, one after the other
    python notebooks/execute.py local_inhibition     # only this one (names or .ipynb paths)
    nice -n 10 python notebooks/execute.py > execute.log 2>&1 &    # on a shared machine

Each notebook runs with its own ``parameters`` cell unchanged (the saved size), in a fresh
temporary folder shared by the notebooks of one invocation: a new run store (``out/runs``;
the reward-variants and sensitivity notebooks reuse the local-inhibition runs of the same
configuration, as they would in a fresh clone) and a new sqlite MLflow store
(``MLFLOW_TRACKING_URI`` is ignored). So no run stored by older code is reused. The executed
notebook replaces the saved one, its figures replace those in ``notebooks/figures/``, its
metadata gets ``growsnn.commit`` (the code's commit) and ``growsnn.executed`` (UTC time), and
after a run of all four the line of ``notebooks/README.md`` that names the commit of the
saved outputs is rewritten.

The code (``growsnn_torch``, ``sim``, ``reproduce``) must be committed: with uncommitted
changes the commit would not say what ran, so the script refuses (one line, exit 2). The
conclusion cells are text written from the outputs: reread them after a run, update their
numbers and the commit they name (``tests/test_notebooks.py`` checks that it is the one
printed). Needs the test extra (nbclient, nbformat, ipykernel).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: In the order they run: the later ones reuse the first one's runs.
NOTEBOOKS = ("local_inhibition", "reward_variants", "sensitivity", "broken_sensor")
README = HERE / "README.md"
#: The README line that names the commit of the saved outputs (rewritten by :func:`stamp_readme`).
STAMP = re.compile(r"^The saved outputs show commit `[^`]*`.*$", re.M)


def notebook_path(name: str) -> Path:
    """``local_inhibition``, ``local_inhibition.ipynb`` or a path -> the notebook's path."""
    path = Path(name)
    if path.suffix != ".ipynb":
        path = HERE / f"{name}.ipynb"
    if not path.is_file():
        raise FileNotFoundError(f"{name!r}: no such notebook (expected one of {NOTEBOOKS})")
    return path.resolve()


def execute(path: Path, folder: Path, commit: str) -> float:
    """Execute ``path`` with ``folder`` as its working folder; save it in place with the
    commit stamp, copy the figures it wrote into ``notebooks/figures``. Returns seconds."""
    import nbclient
    import nbformat

    nb = nbformat.read(path, as_version=4)
    start = time.monotonic()
    client = nbclient.NotebookClient(
        nb, timeout=None, kernel_name="python3", resources={"metadata": {"path": str(folder)}}
    )
    client.execute()  # raises CellExecutionError on the first error; nothing is saved then
    seconds = time.monotonic() - start
    nb.metadata["growsnn"] = {
        "commit": commit,
        "executed": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "seconds": round(seconds),
    }
    figures = folder / "figures"
    for fig in sorted(figures.glob("*.png")) if figures.is_dir() else ():
        shutil.copyfile(fig, HERE / "figures" / fig.name)
    nbformat.write(nb, path)
    return seconds


def stamp_readme(commit: str) -> None:
    """Rewrite the README's line naming the commit the saved outputs show."""
    text = README.read_text(encoding="utf-8")
    day = datetime.now(timezone.utc).strftime("%Y-%m-%d")
    line = (
        f"The saved outputs show commit `{commit}` (executed {day} by "
        "`python notebooks/execute.py`)."
    )
    if not STAMP.search(text):
        raise SystemExit(f"execute.py: error: {README} has no line matching {STAMP.pattern!r}")
    README.write_text(STAMP.sub(line, text, count=1), encoding="utf-8")


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="execute.py", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "notebooks", nargs="*", metavar="NOTEBOOK", help=f"default: all ({', '.join(NOTEBOOKS)})"
    )
    args = parser.parse_args(argv)
    sys.path.insert(0, str(HERE.parent))  # this checkout's code, as the kernels get it below
    from reproduce.gitinfo import short_commit

    try:
        paths = [notebook_path(n) for n in args.notebooks or NOTEBOOKS]
    except FileNotFoundError as exc:
        parser.exit(2, f"execute.py: error: {exc}\n")
    commit = short_commit()
    if commit == "unknown" or commit.endswith("-dirty"):
        parser.exit(
            2,
            f"execute.py: error: the code's commit is {commit!r}; commit growsnn_torch, sim and "
            "reproduce first, so that the stamp says what ran\n",
        )
    os.environ.pop("MLFLOW_TRACKING_URI", None)  # the kernels' store: the fresh one below
    os.environ["PYTHONPATH"] = os.pathsep.join(
        [str(HERE.parent), *filter(None, [os.environ.get("PYTHONPATH")])]
    )  # the kernels import this checkout's code
    with tempfile.TemporaryDirectory(prefix="growsnn-notebooks-") as tmp:
        for path in paths:
            print(f"{path.name}: executing at commit {commit} ...", flush=True)
            seconds = execute(path, Path(tmp), commit)
            print(f"{path.name}: done in {seconds / 60:.1f} min, saved in place", flush=True)
    if {p.stem for p in paths} == set(NOTEBOOKS) and all(p.parent == HERE for p in paths):
        stamp_readme(commit)
        print(f"stamped commit {commit} in notebooks/{README.name}")
    else:
        print(f"notebooks/{README.name} not stamped: it names the commit of all four")
    print("now reread each conclusion cell: update its numbers and the commit it names")


if __name__ == "__main__":
    main()
