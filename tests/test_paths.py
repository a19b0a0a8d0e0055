import pytest

from config import CONFIG_DIR, ConfigError
from runtime.core.paths import load_path

AXES = ("slew", "main", "knuckle")


def test_demo_path_loads(crane):
    spec = load_path(CONFIG_DIR / "paths" / "demo.yaml", crane, AXES)
    assert spec.name == "demo" and len(spec.points) == 4
    assert spec.points[0] == [0.3, 1.60, 1.60]


def test_left_out_actuator_keeps_the_previous_value_and_speed_is_read(tmp_path, crane):
    p = tmp_path / "p.yaml"
    p.write_text("points:\n  - {main: 1.4}\n  - {slew: 0.3, speed: 0.5}\n")
    spec = load_path(p, crane, AXES)
    assert spec.resolve([0.0, 1.3, 1.9]) == [[0.0, 1.4, 1.9], [0.3, 1.4, 1.9]]
    assert spec.speeds == [1.0, 0.5]


@pytest.mark.parametrize(
    "text, message",
    [
        ("points:\n  - {main: 2.5}\n", "points[0].main: 2.5 m is above the main limit 1.81 m"),
        ("points:\n  - {slew: -3}\n", "points[0].slew: -3 rad is below the slew limit -1.6 rad"),
        ("points:\n  - {main: 1.4, jib: 1}\n", "points[0].jib: actuator 'jib' is not driven"),
        ("points:\n  - {main: 1.4, speed: 2}\n", "points[0].speed: expected a number in [0.05, 1]"),
        ("points: []\n", "points: expected a non-empty list"),
        ("points:\n  - {main: 1.4\n  - {slew: 0}\n", "line 3, column"),
    ],
)
def test_bad_path_file_is_refused_naming_point_actuator_and_limit(tmp_path, crane, text, message):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_path(p, crane, AXES)
    assert message in str(err.value), str(err.value)


def test_a_path_file_carries_its_scenarios_start_pose(tmp_path, crane):
    spec = load_path(CONFIG_DIR / "paths" / "demo.yaml", crane, AXES)
    assert spec.start == {"slew": 0.0, "main": 1.30, "knuckle": 1.90, "telescope": 2.0}
    p = tmp_path / "p.yaml"
    p.write_text("points:\n  - {main: 1.4}\n")
    assert load_path(p, crane, AXES).start == {}  # none given: the simulation's rest pose
    p.write_text("start: {knuckle: 1.75}\npoints:\n  - {main: 1.4}\n")
    assert load_path(p, crane, AXES).start == {"knuckle": 1.75}


@pytest.mark.parametrize(
    "start, message",
    [
        ("{main: 2.5}", "start.main: 2.5 m is above the main limit 1.81 m"),
        ("{slew: -3}", "start.slew: -3 rad is below the slew limit -1.6 rad"),
        ("{jib: 1}", "start.jib: 'jib' is no actuator (slew, main, knuckle, telescope)"),
        ("{main: fast}", "start.main: expected a number"),
        ("[1.3, 1.9]", "start: expected a mapping"),
    ],
)
def test_a_bad_start_pose_is_refused_naming_the_actuator(tmp_path, crane, start, message):
    p = tmp_path / "bad.yaml"
    p.write_text(f"start: {start}\npoints:\n  - {{main: 1.4}}\n")
    with pytest.raises(ConfigError) as err:
        load_path(p, crane, AXES)
    assert message in str(err.value), str(err.value)
