import pytest
import yaml

from config import DEFAULT_CRANE, ConfigError, load_crane


def write_variant(tmp_path, mutate):
    data = yaml.safe_load(DEFAULT_CRANE.read_text())
    mutate(data)
    p = tmp_path / "crane.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_shipped_crane_file_has_the_seed_values(crane):
    g = crane.geometry
    assert (g.l1, g.l2, g.l3, g.l4, g.l5, g.l6) == (0.25, 1.569, 2.4, 0.07, 2.429, 0.093)
    assert g.main.offset == 1.3 and g.knuckle.offset == 3.1086
    assert g.main.poly[-1] == 1.291 and g.knuckle.poly[-1] == 1.923
    assert crane.actuators["main"].vmax_in == 0.046 and crane.actuators["knuckle"].wn == 5.0
    assert crane.u_threshold == 0.8


@pytest.mark.parametrize(
    "mutate, key, message",
    [
        (
            lambda d: d["actuators"]["main"].update(vmax_out=-1),
            "actuators.main.vmax_out",
            "expected a number in (0",
        ),
        (
            lambda d: d["actuators"]["main"].update(max=1.0),
            "actuators.main.max",
            "must be greater than min",
        ),
        (lambda d: d["actuators"].update(jib={}), "actuators.jib", "unknown actuator"),
        (lambda d: d["actuators"].pop("knuckle"), "actuators.knuckle", "missing required actuator"),
        (
            lambda d: d["geometry"]["inverse_polynomials"].update(main=[1, 2]),
            "geometry.inverse_polynomials.main",
            "expected 10 numbers",
        ),
        (
            lambda d: d["actuators"]["main"].update(max=2.5),
            "geometry.main_linkage",
            "outside the linkage",
        ),
        (lambda d: d["geometry"].pop("l3"), "geometry.l3", "missing required key"),
    ],
)
def test_malformed_crane_file_is_refused(tmp_path, mutate, key, message):
    p = write_variant(tmp_path, mutate)
    with pytest.raises(ConfigError) as err:
        load_crane(p)
    assert str(err.value).startswith(f"{p}: {key}"), str(err.value)
    assert message in str(err.value)
