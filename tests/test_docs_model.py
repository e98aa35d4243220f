"""docs/model.md cannot drift from the code: its config-key table lists every NetworkConfig
field with the current default, and every code and test reference on the page exists."""

from __future__ import annotations

import ast
import importlib
import re
from dataclasses import fields
from pathlib import Path

import pytest

from growsnn_torch import NetworkConfig

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "model.md"
MODULES = (
    "config|tables|dynamics|compile|cycle|edit|network|growth|events|invariants|checkpoint"
    "|coding|controller|population|slots"
)


def _doc() -> str:
    return DOC.read_text(encoding="utf-8")


def _key_table() -> dict[str, str]:
    text = _doc()
    start, end = "<!-- config-keys:start -->", "<!-- config-keys:end -->"
    assert start in text and end in text, "docs/model.md lost its config-key table markers"
    rows = {}
    for line in text.split(start, 1)[1].split(end, 1)[0].splitlines():
        m = re.match(r"\|\s*`(\w+)`\s*\|\s*`([^`]*)`\s*\|", line)
        if m:
            assert m.group(1) not in rows, f"{m.group(1)} is listed twice"
            rows[m.group(1)] = m.group(2)
    return rows


def test_every_config_key_is_listed_with_its_current_default() -> None:
    table = _key_table()
    defaults = NetworkConfig()
    names = [f.name for f in fields(NetworkConfig)]
    missing = [n for n in names if n not in table]
    assert not missing, f"docs/model.md's config-key table lacks {missing}: add a row for each"
    stale = sorted(set(table) - set(names))
    assert not stale, f"docs/model.md lists keys NetworkConfig no longer has: {stale}"
    for name in names:
        documented = ast.literal_eval(table[name])
        actual = getattr(defaults, name)
        assert type(documented) is type(actual) and documented == actual, (
            f"docs/model.md gives {name} = {table[name]}, config.py's default is {actual!r}"
        )


def test_every_paper_equation_has_a_row() -> None:
    text = _doc()
    for n in range(2, 11):
        assert re.search(rf"^\| Eq\. {n} ", text, re.M), f"no row for Eq. {n}"


def test_every_code_reference_exists() -> None:
    found = re.findall(rf"`((?:{MODULES})\.[A-Za-z_][\w.]*)`", _doc())
    refs = {ref for ref in found if not ref.endswith(".py")}  # file names, not code
    assert len(refs) > 20
    for ref in sorted(refs):
        module, *attrs = ref.split(".")
        obj = importlib.import_module(f"growsnn_torch.{module}")
        for attr in attrs:
            assert hasattr(obj, attr), f"docs/model.md refers to {ref}, which does not exist"
            obj = getattr(obj, attr)


TEST_REFS = re.findall(r"(test_\w+\.py)::(test_\w+)", DOC.read_text(encoding="utf-8"))


@pytest.mark.parametrize("test_file", sorted({file for file, _ in TEST_REFS}))
def test_every_test_reference_exists(test_file: str) -> None:
    tree = ast.parse((ROOT / "tests" / test_file).read_text(encoding="utf-8"))
    defined = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    cited = {name for file, name in TEST_REFS if file == test_file}
    assert cited <= defined, f"docs/model.md cites {sorted(cited - defined)} in {test_file}"
