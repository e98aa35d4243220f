"""The kinematic simulator still makes the trajectories it made when the fixture was written
(tests/kinkit.py): every robot, alone in a single env and in vector envs of any size, order
and mix of worlds, bit for bit — poses, sonars, rewards, flags, infos and resume state."""

from __future__ import annotations

import numpy as np
import pytest
from kinkit import FIXTURE, Recording, differences, record_solo, record_vector, robots

ROBOTS = robots()  # (the shared map's robots only where the map is present)


@pytest.fixture(scope="module")
def recorded() -> tuple[Recording, dict[str, np.ndarray]]:
    held: dict[str, np.ndarray] = {}
    rec = Recording.load(FIXTURE, held)
    missing = [r.key for r in ROBOTS if r.key not in rec.keys]
    assert not missing, f"robots missing from {FIXTURE.name}: {missing}"
    return rec, held


def check(group, recorded, how) -> None:
    want, held = recorded
    got = Recording([r.key for r in group])
    how(group, held, got)
    assert not differences(got, want, got.keys), "\n".join(differences(got, want, got.keys))


def test_the_fixture_covers_contacts_resets_and_every_world(recorded) -> None:
    want, _ = recorded
    crashes = {k: int(want.crash[k].sum()) for k in want.keys}
    assert sum(crashes.values()) >= 40 and sum(v > 0 for v in crashes.values()) >= 15
    assert {r.scenario for r in ROBOTS} >= {"office", "gen3", "mixed"}
    # the mixed scenario's short episodes reset within the recording (cycle back to 0)
    assert (want.pose["mixed.0"][151] == want.pose["mixed.0"][0]).all()


def test_each_robot_alone_in_a_single_env(recorded) -> None:
    check(ROBOTS, recorded, record_solo)


def test_each_scenario_as_one_vector_env_in_reverse_order(recorded) -> None:
    for name in dict.fromkeys(r.scenario for r in ROBOTS):
        check([r for r in ROBOTS if r.scenario == name][::-1], recorded, record_vector)


def test_all_robots_of_every_world_in_one_shuffled_vector_env(recorded) -> None:
    order = np.random.default_rng(5).permutation(len(ROBOTS))
    check([ROBOTS[i] for i in order], recorded, record_vector)


@pytest.mark.parametrize("key", ["office.5", "mixed.2"])
def test_a_vector_env_of_one(recorded, key) -> None:
    check([r for r in ROBOTS if r.key == key], recorded, record_vector)
