"""MobileRobots 2D-Map parsing: a hand-written map, AMROffice.map when present, refusals."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
from fuzzkit import examples
from hypothesis import given, settings
from hypothesis import strategies as st

from sim import MapFormatError, PeoplebotWanderEnv, WanderConfig, load_map, parse_map
from sim.resolve import resolve_world

SMALL = """2D-Map
MinPos: -1000 -1000
MaxPos: 4000 3000
NumPoints: 3
NumLines: 4
Resolution: 100
Cairn: RobotHome 1200 -400 90.0 "" ICON "home"
Cairn: Dock 0 0 0 "" ICON "Dock"
Cairn: Sim.BoxObstacle 0 0 0 "" ICON "" 2000 1000 2500 1600
Cairn: ForbiddenLine 0 0 0 "" ICON "" 10 10 20 20
LINES
-1000 -1000 4000 -1000
4000 -1000 4000 3000
4000 3000 -1000 3000
-1000 3000 -1000 -1000
DATA
0 0
100 100
-200 300
"""


def shared_map() -> Path:
    root = os.environ.get("GROWSNN_SHARED")
    base = Path(root) if root else Path(__file__).resolve().parents[2] / "shared"
    return base / "maps" / "AMROffice.map"


def test_hand_written_map(tmp_path: Path) -> None:
    path = tmp_path / "small.map"
    path.write_text(SMALL)
    m = load_map(path)
    assert m.version == "2D-Map"
    assert m.header_value("Resolution") == "100"
    assert m.lines.shape == (4, 4) and m.points.shape == (3, 2)
    assert m.lines[1].tolist() == [4000, -1000, 4000, 3000]
    kinds = [c.kind for c in m.cairns]
    assert kinds == ["RobotHome", "Dock", "Sim.BoxObstacle", "ForbiddenLine"]
    assert m.cairns[0].name == "home" and m.cairns[0].line == 7
    x, y, yaw = m.start_pose_m()  # RobotHome wins over Dock
    assert (x, y) == (1.2, -0.4) and yaw == pytest.approx(math.pi / 2)
    (box,) = m.boxes_m()
    assert (box.cx, box.cy, box.sx, box.sy) == pytest.approx((2.25, 1.3, 0.5, 0.6))
    world = m.to_world()
    assert len(world.walls) == 4 and world.bounds == pytest.approx((-1.0, -1.0, 4.0, 3.0))
    # the env drives in it, starting at RobotHome; the box is a real obstacle for the sonar
    env = PeoplebotWanderEnv(WanderConfig(world=str(path)))
    obs, info = env.reset(seed=0)
    assert info["pose"][:2] == pytest.approx((1.2, -0.4), abs=0.01)
    assert obs.shape == (6,) and np.all(obs < 5.0)
    env.close()


def test_box_without_rectangle_gets_default_size() -> None:
    m = parse_map('2D-Map\nCairn: Sim.BoxObstacle 1000 2000 0 "" ICON "b"\n', "x.map")
    (box,) = m.boxes_m()
    assert (box.cx, box.cy, box.sx, box.sy) == (1.0, 2.0, 0.5, 0.5)
    assert m.start_pose_m() == (0.0, 0.0, 0.0)  # no lines, no home: origin


@pytest.mark.skipif(not shared_map().is_file(), reason="AMROffice.map (GPL data) not present")
def test_amroffice_map() -> None:
    m = load_map(shared_map())
    assert int(m.header_value("NumLines")) == 243 == len(m.lines)
    assert int(m.header_value("NumPoints")) == len(m.points)
    assert sum(c.kind == "Sim.BoxObstacle" for c in m.cairns) == 5
    dock = next(c for c in m.cairns if c.kind == "Dock")
    assert (dock.x, dock.y, dock.theta_deg) == (-2822, -2937, -91.9)
    lo = np.asarray(m.header_value("LineMinPos").split(), float)
    hi = np.asarray(m.header_value("LineMaxPos").split(), float)
    assert np.all(m.lines[:, [0, 1]].min(axis=0) >= lo - 1)
    assert np.all(np.maximum(m.lines[:, :2], m.lines[:, 2:]).max(axis=0) <= hi + 1)
    world = resolve_world(str(shared_map()))
    assert len(world.walls) == 243 + 4 and len(world.boxes) == 5  # + the enclosure
    env = PeoplebotWanderEnv(WanderConfig(world=str(shared_map())))
    obs, info = env.reset(seed=0)
    assert not info["bumper_front"] and not info["bumper_rear"]
    for _ in range(20):
        obs, *_ = env.step(np.array([0.5, 0.5], np.float32))
    assert np.all((obs >= 0.1) & (obs <= 5.0))
    env.close()


GOOD_TAIL = "LINES\n0 0 1000 0\n"


@pytest.mark.parametrize(
    ("text", "line", "what"),
    [
        ("", 1, "empty"),
        ("3D-Map\n" + GOOD_TAIL, 1, "first line"),
        ("2D-Map\nthis is not a header\n" + GOOD_TAIL, 2, "Key: value"),
        ("2D-Map\nLINES\n0 0 1000\n", 3, "expected 4 numbers"),
        ("2D-Map\nLINES\n0 0 1000 zero\n", 3, "not a number"),
        ("2D-Map\nLINES\n0 0 1e9 0\n", 3, "finite coordinate"),
        ("2D-Map\nLINES\n0 0 nan 0\n", 3, "finite coordinate"),
        ("2D-Map\nNumLines: 3\n" + GOOD_TAIL, 4, "header NumLines: 3"),
        ("2D-Map\nNumLines: many\n" + GOOD_TAIL, 2, "not an integer"),
        ('2D-Map\nCairn: Dock 0 0 0 "unterminated ICON x\n' + GOOD_TAIL, 2, "quoting"),
        ("2D-Map\nCairn: Dock 0 0\n" + GOOD_TAIL, 2, "Cairn needs"),
        ('2D-Map\nCairn: Dock 0 zero 0 "" ICON "d"\n' + GOOD_TAIL, 2, "not a number"),
        ("2D-Map\nMinPos: 0 0\n", 2, "nothing to map"),
        ("2D-Map\nLINES\n0 0 1000 0\nDATA\n5\n", 5, "expected 2 numbers"),
    ],
)
def test_malformed_maps_refused_with_line(tmp_path: Path, text: str, line: int, what: str) -> None:
    path = tmp_path / "bad.map"
    path.write_text(text)
    with pytest.raises(MapFormatError, match=what) as e:
        load_map(path)
    msg = str(e.value)
    assert str(path) in msg and "\n" not in msg
    assert f"{path}:{line}:" in msg
    assert isinstance(e.value, ValueError)


def test_binary_content_refused(tmp_path: Path) -> None:
    path = tmp_path / "bin.map"
    path.write_bytes(b"2D-Map\nLINES\n0 0 1 1\n\x00\x01\xff\xfe\x89PNG")
    with pytest.raises(MapFormatError, match=r"bin\.map:4: "):
        load_map(path)
    with pytest.raises(MapFormatError, match="cannot read"):
        load_map(tmp_path / "missing.map")


def test_world_spec_validation(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="expected 'office', gen:SEED or a path to a .map"):
        resolve_world("kitchen")
    with pytest.raises(ValueError, match="no such .map file"):
        resolve_world(str(tmp_path / "nope.map"))


@settings(max_examples=examples(300), deadline=None)
@given(
    st.one_of(
        st.binary(max_size=300),
        st.text(max_size=300),
        st.lists(
            st.sampled_from(
                [
                    "2D-Map",
                    "LINES",
                    "DATA",
                    "NumLines: 1",
                    "0 0 10 10",
                    "5 5",
                    "Cairn: Dock",
                    'Cairn: Dock 1 2 3 "" ICON "d"',
                    "x: y",
                    "1e400 0 0 0",
                    '"',
                    "NumPoints: 2",
                ]
            ),
            max_size=12,
        ).map(lambda ls: "\n".join(ls)),
    )
)
def test_fuzz_parse_or_map_format_error(data: bytes | str) -> None:
    try:
        m = parse_map(data, "fuzz.map")
    except MapFormatError as e:
        assert str(e).startswith("fuzz.map:")
        return
    assert m.lines.ndim == 2 and m.lines.shape[1] == 4
    assert np.all(np.isfinite(m.lines)) and np.all(np.abs(m.lines) <= 1e7)


def test_a_map_with_a_doorway_to_the_outside_is_enclosed(tmp_path: Path) -> None:
    """A map's walls are closed by their bounding box (unless a wall already is a side), so a
    robot cannot leave through a gap into free space that never ends; the small map's four
    walls are that box already."""
    m = parse_map(
        "2D-Map\nLINES\n0 0 4000 0\n4000 0 4000 3000\n4000 3000 2500 3000\n1500 3000 0 3000\n"
        "0 3000 0 0\n1000 1000 2000 1000\nDATA\n",
        "door.map",
    )
    world = m.to_world()
    added = world.walls[len(m.lines) :]
    assert [(w.x1, w.y1, w.x2, w.y2) for w in added] == [(4.0, 3.0, 0.0, 3.0)]  # the top side
    assert len(m.to_world(enclose=False).walls) == len(m.lines)
    path = tmp_path / "small.map"
    path.write_text(SMALL)
    assert len(load_map(path).to_world().walls) == 4
    # driving straight at the doorway, the robot stops at the enclosure
    path = tmp_path / "door.map"
    path.write_text(
        '2D-Map\nCairn: RobotHome 2000 2000 90 "" ICON "home"\nLINES\n0 0 4000 0\n'
        "4000 0 4000 3000\n4000 3000 2500 3000\n1500 3000 0 3000\n0 3000 0 0\nDATA\n"
    )
    env = PeoplebotWanderEnv(WanderConfig(world=str(path)))
    env.reset(seed=0)
    for _ in range(100):
        _, _, _, _, info = env.step(np.array([1.0, 1.0], dtype=np.float32))
    assert info["pose"][1] < 3.0 and info["crashes"] >= 1
    env.close()
