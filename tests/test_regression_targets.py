"""Regression against the stored targets of the robot experiment (reproduce/reference/).

`reproduce/targets.py` at its full size judges every target on held-out seeds and validation
worlds. Four stored documents: today's defaults (``targets.json``), the two candidates a
grid on training runs chose: the defaults with θ_R⁻ = 10
(``targets_theta_R_negative_10.json``) and with ``prune_unfireable``
(``targets_prune_unfireable.json``), and the best trial of the constants search
(``targets_search_trial_37.json``, reproduce/search.py). Each is checked for its protocol (the
script's full size, the configuration it names), for its verdicts (each one follows from its
stored figures), and the docs must report each target's status from it, so that neither the
verdicts nor the docs can go stale silently. (The script itself at tiny size:
tests/test_reproduce_targets.py.)
"""

from __future__ import annotations

import dataclasses
import re

import pytest
from references import REFERENCE, load_reference

from reproduce import targets
from reproduce.config import ExperimentConfig

#: Stored document -> the --set overrides it was made with.
STORED = {
    "targets.json": [],
    "targets_theta_R_negative_10.json": ["network.theta_R_negative=10"],
    "targets_prune_unfireable.json": ["network.prune_unfireable=true"],
    # the best trial of a reproduce/search.py study on training runs
    "targets_search_trial_37.json": [
        "network.activity_pivot=0.20392111047341488",
        "network.class_axon_rate=0.0076232066026479415",
        "network.dendrite_active_threshold=0.08068112362072405",
        "network.eta_a=0.10162247146774248",
        "network.eta_d=0.00992010089854038",
        "network.local_inhibition_radius=0.610026375485142",
        "network.phi_i_silent=-0.23252400096741022",
        "network.prune_threshold=0.13427436685842753",
        "network.prune_unfireable=true",
        "network.punishment_trace_decay=0.8099658258726739",
        "network.punishment_trace_gain=2.863057258158924",
        "network.reward_potential_decay=0.9757731390028551",
        "network.theta_R_negative=3.485610399442353",
        "network.theta_R_positive=15.964255929546741",
        "network.young_cycles=299",
    ],
}

#: The size flags of targets.py and their defaults: the size each target is stated for.
SIZE_FLAGS = ("office_seeds", "amroffice_seeds", "worlds", "world_seeds", "sonar_seeds")
SIZE_FLAGS += ("world_change_seeds", "fig_seeds", "cycles")

DOCS = REFERENCE.parent.parent / "docs" / "results.md"
README = REFERENCE.parent.parent / "README.md"


@pytest.fixture(scope="module", params=list(STORED))
def stored(request) -> tuple[str, dict]:
    return request.param, load_reference(request.param)


def test_each_stored_document_is_the_full_protocol_of_its_configuration(stored) -> None:
    name, doc = stored
    defaults = {f.name: f.default for f in dataclasses.fields(targets.Args)}
    for flag in SIZE_FLAGS:
        assert doc["args"][flag] == defaults[flag], (name, flag)
    assert doc["selected"] == list(targets.PARTS) and doc["set"] == STORED[name]
    assert doc["summary"]["judged"] == doc["summary"]["targets"] == len(targets.TARGETS)
    assert doc["summary"]["at_target_size"] is True
    expected = ExperimentConfig().with_overrides(STORED[name])
    assert doc["config_hash"] == expected.config_hash(), f"{name} is not of today's code's config"
    assert doc["held_out"] == {"seeds": [0, 99], "worlds": ["gen:1000", "gen:1999"]}


def test_each_verdict_follows_from_its_stored_figures(stored) -> None:
    _, doc = stored
    assert [t["name"] for t in doc["targets"]] == list(targets.TARGETS)
    for t in doc["targets"]:
        assert t["conditions"], t["name"]
        assert t["met"] is all(targets.holds(c) for c in t["conditions"]), t["name"]
        assert t["status"] == ("met" if t["met"] else "not met")
    assert doc["summary"]["met"] == sum(t["met"] for t in doc["targets"])


def _status_cells(text: str) -> dict[str, list[str]]:
    """Each target's row in the docs' table of targets: its name -> the cells after it."""
    rows: dict[str, list[str]] = {}
    for line in text.splitlines():
        m = re.match(r"\| `([a-z_0-9]+\.[a-z_0-9]+)` \|(.*)\|\s*$", line)
        if m and m.group(1) in targets.TARGETS:
            rows[m.group(1)] = [c.strip() for c in m.group(2).split("|")]
    return rows


def test_docs_report_each_target_met_or_not_from_the_stored_documents() -> None:
    """docs/results.md's table of targets has one row per target with the stored status of
    today's defaults and of each candidate (met / not met, in the order of STORED); it and
    the README quote how many each met."""
    text = DOCS.read_text(encoding="utf-8")
    readme = README.read_text(encoding="utf-8")
    rows = _status_cells(text)
    assert set(rows) == set(targets.TARGETS), "docs/results.md lacks a row of some target"
    for column, name in enumerate(STORED):
        doc = load_reference(name)
        for t in doc["targets"]:
            cell = rows[t["name"]][column]
            status = "not met" if "not met" in cell else "met" if "met" in cell else None
            assert status == t["status"], (name, t["name"], cell)
        count = f"{doc['summary']['met']} of {doc['summary']['targets']}"
        assert count in text and count in readme, f"the docs do not quote {name}'s {count}"
