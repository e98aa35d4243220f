"""Reward formulas of Sect. 6 (run1/run2/run3) on constructed inputs."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.rewards import (
    RewardConfig,
    RewardFunction,
    RewardInput,
    RewardOutput,
    Run1Reward,
    Run2Reward,
    Run3Reward,
    make_reward,
)


def inp(
    v: float = 0.0,
    w: float = 0.0,
    crash: bool = False,
    front: bool = False,
    rear: bool = False,
    cycle: int = 100,
    step: float | None = None,
    xy: tuple[float, float] = (0.0, 0.0),
) -> RewardInput:
    return RewardInput(
        crash=crash,
        bumper_front=front or crash,
        bumper_rear=rear,
        v_norm=v,
        w_norm=w,
        distance_step_m=abs(v) * 0.075 if step is None else step,
        distance_total_m=0.0,
        cycle=cycle,
        dt=0.1,
        x_m=xy[0],
        y_m=xy[1],
    )


@pytest.mark.parametrize("name", ["run1", "run2", "run3"])
def test_crash_is_minus_one_and_backing_out_is_rewarded(name: str) -> None:
    c = RewardConfig()
    r = make_reward(name, c)
    assert r(inp(v=0.5, crash=True)).value == c.crash_value == -1.0
    held = r(inp(v=0.0, front=True))
    assert held.value == c.pressed_value < 0 and held.terms["held"] == c.pressed_value
    out = r(inp(v=-0.4, front=True))  # backing away from the pressed front bumper: recovery
    assert out.value == pytest.approx(c.backward_recover_gain * 0.4) and out.value > 0
    assert out.terms["recovering"] == 1.0
    out = r(inp(v=-0.4))  # bumper released, still within the recovery window
    assert out.value > 0
    for _ in range(10):  # keeps backing: after 0.15 m the window closes → punished again
        out = r(inp(v=-0.4))
    assert out.terms["recovering"] == 0.0


def test_backward_outside_recovery_is_punished() -> None:
    c = RewardConfig()
    out = Run1Reward(c)(inp(v=-0.6))
    assert out.value == pytest.approx(-c.backward_penalty * 0.6) and out.value < 0
    assert out.terms["backward"] < 0


def test_run1_forward_only_and_standing_still_zero() -> None:
    r = Run1Reward()
    assert r(inp(v=0.0)).value == 0.0
    assert r(inp(v=0.8, w=0.0, cycle=0)).value == pytest.approx(0.8 * 0.5, rel=0.01)


def test_forward_reward_grows_with_distance_and_saturates() -> None:
    r = Run1Reward()
    first = r(inp(v=1.0, step=0.0)).value
    for _ in range(50):
        mid = r(inp(v=1.0, step=0.1)).value  # 5 m since the last crash
    for _ in range(200):
        late = r(inp(v=1.0, step=0.1)).value
    assert first == pytest.approx(0.5) and mid == pytest.approx(0.75, abs=0.01)
    assert late == 1.0
    r(inp(v=1.0, crash=True))
    for _ in range(31):
        after = r(inp(v=1.0, step=0.0))
    assert after.value == pytest.approx(0.5)  # distance since the crash restarts


def test_circling_discouraged_more_as_time_goes_on() -> None:
    early, late = Run1Reward(), Run1Reward()
    e = early(inp(v=0.6, w=0.8, cycle=0)).value
    m = late(inp(v=0.6, w=0.8, cycle=2500)).value
    x = late(inp(v=0.6, w=0.8, cycle=10000)).value
    straight = late(inp(v=0.6, w=0.0, cycle=10000)).value
    assert e > m > x >= 0.0 and straight > x
    assert x == pytest.approx(0.6 * 0.5 * (1 - 0.8), rel=0.05)


def test_run2_activity_reward_after_sustained_bad_feedback() -> None:
    c = RewardConfig()
    r2, r1 = Run2Reward(c), Run1Reward(c)
    # good feedback: backward is punished as in run1
    for _ in range(60):
        r2(inp(v=0.8))
    assert r2(inp(v=-0.5)).value < 0
    # backing for a while is bad feedback: once the window's mean drops below the threshold
    # a burst starts in which backing is rewarded ...
    values = [r2(inp(v=-0.5)) for _ in range(c.activity_window + 5)]
    bursts = [k for k, out in enumerate(values) if out.terms["activity_on"] == 1.0]
    assert bursts, "no activity burst after sustained bad feedback"
    first = bursts[0]
    assert values[first].value == pytest.approx(c.activity_gain * 0.5)
    assert all(out.value < 0 for out in values[:first])
    # ... for activity_duration cycles, then a cooldown in which backing is punished again
    rest = [r2(inp(v=-0.5)) for _ in range(c.activity_duration + 10)]
    on = sum(out.terms["activity_on"] == 1.0 for out in values[first:] + rest)
    assert on == c.activity_duration
    assert rest[-1].value < 0 and rest[-1].terms["activity_on"] == 0.0
    for _ in range(120):
        assert r1(inp(v=-0.5)).value < 0  # run1 has no activity reward


@pytest.mark.parametrize("config", [RewardConfig(), RewardConfig(slow_penalty=0.3, slow_speed=0.2)])
def test_run3_punishes_no_or_small_forward_movement(config: RewardConfig) -> None:
    """Below ``slow_speed`` (not recovering, no contact) run3 gives ``-slow_penalty``: the
    defaults and a config with other constants, so the value is the field, not a literal."""
    r3, r1 = Run3Reward(config), Run1Reward(config)
    slow = -config.slow_penalty
    assert slow < 0
    assert r3(inp(v=0.0)).value == pytest.approx(slow)
    assert r3(inp(v=0.5 * config.slow_speed)).value == pytest.approx(slow)
    assert r3(inp(v=0.0, w=1.0)).value == pytest.approx(slow)  # spinning on the spot
    assert r3(inp(v=0.0)).terms["slow"] == pytest.approx(slow)
    assert r3(inp(v=config.slow_speed + 0.3)).value > 0
    assert r1(inp(v=0.0)).value == 0.0


def test_steady_forward_driving_gives_clear_positive_reward() -> None:
    r = Run3Reward()
    values = [
        r(inp(v=0.8, w=0.05, cycle=c, step=0.08, xy=(0.08 * c, 0.0))).value for c in range(3000)
    ]
    mean = sum(values) / len(values)
    assert mean > 0.4  # paper: successful runs average 0.2-0.37 including crashes


def test_run3_punishes_circling_on_the_spot_by_net_displacement() -> None:
    c = RewardConfig()
    radius = 0.2  # a tight circle: fast wheels, little net movement
    circling, straight = Run3Reward(c), Run3Reward(c)
    circ, line = [], []
    for k in range(3 * c.progress_window):
        a = 0.4 * k
        circ.append(
            circling(inp(v=0.5, w=0.9, step=0.08, xy=(radius * math.cos(a), radius * math.sin(a))))
        )
        line.append(straight(inp(v=0.5, w=0.0, step=0.05, xy=(0.05 * k, 0.0))))
    # before the window is full nothing is known about progress; after it, circling is punished
    assert all(out.terms["slow"] == 0.0 for out in circ[: c.progress_window - 1])
    assert all(out.value == -c.slow_penalty for out in circ[c.progress_window :])
    assert all(out.value > 0 for out in line)
    run1 = Run1Reward(c)  # only run3 punishes small forward movement
    assert all(
        run1(inp(v=0.5, w=0.9, xy=(radius * math.cos(0.4 * k), radius * math.sin(0.4 * k)))).value
        >= 0
        for k in range(3 * c.progress_window)
    )


def test_state_round_trip_continues_identically() -> None:
    a = Run3Reward()
    seq = [inp(v=0.3), inp(v=0.6, crash=True), inp(v=-0.2, front=True), inp(v=-0.3)]
    seq += [inp(v=0.0)] * 30 + [inp(v=-0.4)] * 5 + [inp(v=0.7, w=0.3)] * 10
    for x in seq[:20]:
        a(x)
    b = Run3Reward()
    b.set_state(a.get_state())
    for x in seq[20:]:
        assert a(x) == b(x)


def test_step_gives_what_call_gives_for_every_reward_function() -> None:
    """``step`` (the fields one by one, as the fleet calls it) and ``__call__`` (a
    RewardInput) are one rule: the built-in rewards in twin instances, and a function that
    only defines ``__call__`` (the ABC's ``step`` builds the input for it)."""

    class Forward(RewardFunction):
        def reset(self) -> None: ...

        def __call__(self, x: RewardInput) -> RewardOutput:
            return RewardOutput(x.v_norm * x.dt, {"forward": x.v_norm})

    seq = [inp(v=0.3), inp(v=0.6, crash=True), inp(v=-0.2, front=True), inp(v=-0.3)]
    seq += [inp(v=0.0, xy=(0.01 * k, 0.0)) for k in range(40)] + [inp(v=0.7, w=0.3)] * 10
    fields = [f.name for f in dataclasses.fields(RewardInput)]
    for make in (Run1Reward, Run2Reward, Run3Reward, Forward):
        by_call, by_step = make(), make()
        for x in seq:
            out = by_call(x)
            assert by_step.step(*(getattr(x, f) for f in fields)) == (out.value, out.terms)


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="activity_window=0"):
        RewardConfig(activity_window=0)
    with pytest.raises(ValueError, match="distance_gain0=1.5"):
        RewardConfig(distance_gain0=1.5)
    with pytest.raises(ValueError, match="reward='run4'"):
        make_reward("run4")


flt = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(
    st.sampled_from(["run1", "run2", "run3"]),
    st.lists(st.tuples(flt, flt, st.booleans(), st.booleans(), st.booleans(),
                       st.floats(0, 0.2), st.integers(0, 30000)), min_size=1, max_size=80),
)  # fmt: skip
def test_values_always_in_range(name: str, seq: list) -> None:
    r = make_reward(name)
    for v, w, crash, front, rear, step, cycle in seq:
        out = r(inp(v=v, w=w, crash=crash, front=front, rear=rear, cycle=cycle, step=step))
        assert -1.0 <= out.value <= 1.0
        assert all(isinstance(t, float) for t in out.terms.values())


@pytest.mark.parametrize("name", ["run1", "run2", "run3"])
def test_punish_recovering_keeps_the_collision_punished_until_the_robot_backs_off(
    name: str,
) -> None:
    off, on = RewardConfig(), RewardConfig(punish_recovering=True, recovering_value=-0.7)
    plain, strict = make_reward(name, off), make_reward(name, on)
    for r in (plain, strict):
        assert r(inp(v=0.5, crash=True)).value == -1.0
    # released but still recovering, driving forward again: the default pays the forward
    # reward, the option keeps punishing
    assert plain(inp(v=0.5)).value > 0
    out = strict(inp(v=0.5))
    assert out.value == -0.7 and out.terms["recovering"] == 1.0
    # backing away is rewarded with or without the option
    assert strict(inp(v=-0.4)).value == pytest.approx(on.backward_recover_gain * 0.4)
    for _ in range(10):  # after recover_distance_m the window closes: forward pays again
        strict(inp(v=-0.4))
    assert strict(inp(v=0.5)).value > 0


@pytest.mark.parametrize("name", ["run1", "run2", "run3"])
def test_a_contact_is_held_unless_the_robot_really_moves_away_from_it(name: str) -> None:
    """A robot stalled against a wall measures a speed of a few mm/s of either sign, and one
    wedged with both bumpers pressed (diagonally in a corner, or scraping a wall sideways)
    cannot move away from both: neither is recovery, both are a held contact. Counting them
    as recovery left wedged robots at a reward of 0 for the rest of the run (no learning)."""
    c = RewardConfig()
    r = make_reward(name, c)
    r(inp(v=0.5, crash=True))
    jitter = -0.5 * c.away_speed  # ~ -19 mm/s: the wheels bounce, the robot does not leave
    assert r(inp(v=jitter, front=True)).terms["held"] == c.pressed_value
    assert r(inp(v=jitter, front=True)).value == c.pressed_value
    for v in (-0.6, 0.0, 0.6):  # both bumpers pressed: every direction is into a contact
        out = r(inp(v=v, front=True, rear=True))
        assert out.value == c.pressed_value and out.terms["held"] == c.pressed_value
    out = r(inp(v=-0.4, front=True))  # backing off the front contact at a real speed
    assert out.terms["held"] == 0.0 and out.value == pytest.approx(c.backward_recover_gain * 0.4)
    out = r(inp(v=0.4, rear=True))  # driving off a rear contact
    assert out.terms["held"] == 0.0 and out.value > 0
