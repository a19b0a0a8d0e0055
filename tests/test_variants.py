"""Seeded random plant variants (plant_emulator.variants), the robustness survey's plants."""

import copy
import inspect

import pytest

from config import ConfigError
from plant_emulator import variants as V
from plant_emulator.model import CraneEmulator
from plant_emulator.params import _plant_data, load_emulator, resolve_plant


@pytest.fixture(scope="module")
def nominal():
    path = resolve_plant("nominal")
    data, origin = _plant_data(path)
    return data, origin, path


def test_the_same_seed_gives_the_same_variants_and_another_seed_others():
    a, b = V.make_variants(3, 11), V.make_variants(3, 11)
    assert [v.data for v in a] == [v.data for v in b]
    assert [v.drawn for v in a] == [v.drawn for v in b]
    assert len({v.drawn["payload_kg"] for v in a}) == 3  # the variants differ from each other
    other = V.make_variants(3, 12)
    assert all(x.data != y.data for x, y in zip(a, other, strict=True))
    # variant i is the same whatever the count asked for
    assert V.make_variants(5, 11)[2].data == a[2].data


def test_every_drawn_parameter_lies_in_its_stated_range(nominal):
    base = load_emulator("nominal")
    for v in V.make_variants(12, 3):
        p = v.params()
        lo, hi = V.PAYLOAD_RANGE
        assert lo <= p.payload_mass <= hi
        assert p.payload_mass == v.payload_mass == v.drawn["payload_kg"]
        for name in V.CYLINDERS:
            c, c0, d = p.cylinder(name), base.cylinder(name), v.drawn["cylinders"][name]
            for ratio, (lo, hi), key in (
                (c.qmax / c0.qmax, V.QMAX_FACTOR, "qmax_factor"),
                (c.area_a / c0.area_a, V.AREA_FACTOR, "area_a_factor"),
                (c.area_b / c0.area_b, V.AREA_FACTOR, "area_b_factor"),
                (c.coulomb / c0.coulomb, V.COULOMB_FACTOR, "coulomb_factor"),
            ):
                assert lo <= ratio <= hi, (v.name, name, key)
                assert ratio == pytest.approx(d[key], abs=1e-4)  # the report says what was drawn
            for shift, key in (
                (c.deadband_out - c0.deadband_out, "deadband_out_shift"),
                (c.deadband_in - c0.deadband_in, "deadband_in_shift"),
            ):
                assert V.DEADBAND_SHIFT[0] <= shift <= V.DEADBAND_SHIFT[1], (v.name, name, key)
                assert shift == pytest.approx(d[key], abs=1e-4)
        # what is not varied stays the base plant's
        assert p.values["m_main"] == base.values["m_main"]
        assert p.wire_length == base.wire_length


def test_the_draws_spread_over_their_ranges():
    """Not a constant nor a narrow band: over 40 variants each factor covers most of its range
    on both sides of the base value."""
    vs = V.make_variants(40, 5)
    payloads = [v.drawn["payload_kg"] for v in vs]
    assert min(payloads) < 150 and max(payloads) > 450
    q = [v.drawn["cylinders"]["knuckle"]["qmax_factor"] for v in vs]
    assert min(q) < 0.9 and max(q) > 1.1
    f = [v.drawn["cylinders"]["main"]["coulomb_factor"] for v in vs]
    assert min(f) < 0.7 and max(f) > 1.4


def test_each_variant_loads_and_the_emulator_accepts_its_payload():
    for v in V.make_variants(2, 1):
        emu = CraneEmulator(v.params())  # the stability check runs here
        emu.reset(payload_mass=v.payload_mass)
        emu.step([0.0] * 5)


def test_a_variant_too_stiff_for_the_plant_step_gets_one_the_stability_check_accepts(nominal):
    data, origin, path = nominal
    stiff = copy.deepcopy(data)
    stiff["oil"]["bulk_modulus"] *= 25.0  # every oil-column mode five times as fast
    with pytest.raises(Exception, match="too large"):
        CraneEmulator(V.make_variant(stiff, 1, 0, origin=origin, path=path).params(), step_s=0.0002)
    v = V.make_variant(stiff, 1, 0, origin=origin, path=path)
    p = v.params()
    assert v.drawn["step_s"] == p.step_s < data["numerics"]["step_s"]
    assert p.tick_s / p.step_s == pytest.approx(round(p.tick_s / p.step_s), abs=1e-9)
    CraneEmulator(p)  # accepted at its own step
    ok = V.make_variant(data, 1, 0, origin=origin, path=path)
    assert CraneEmulator(ok.params()).h == ok.drawn["step_s"]


def test_the_payload_range_lies_within_what_the_stability_check_covers():
    lo, hi = inspect.signature(CraneEmulator).parameters["payload_range"].default
    assert lo <= V.PAYLOAD_RANGE[0] < V.PAYLOAD_RANGE[1] <= hi


def test_the_base_mapping_is_left_as_it_was(nominal):
    data, origin, path = nominal
    before = copy.deepcopy(data)
    V.make_variant(data, 1, 0, origin=origin, path=path)
    assert data == before


def test_oil_temperature_is_drawn_where_the_base_plant_has_one(nominal):
    data, origin, path = nominal
    with_t = copy.deepcopy(data)
    with_t.setdefault("oil", {})["temperature_c"] = 40.0
    without = copy.deepcopy(data)
    without.get("oil", {}).pop("temperature_c", None)
    temps = []
    for i in range(10):
        v = V.make_variant(with_t, 2, i, origin=origin, path=path)
        t = v.drawn["oil_temperature_c"]
        assert V.OIL_TEMPERATURE_C[0] <= t <= V.OIL_TEMPERATURE_C[1]
        assert v.data["oil"]["temperature_c"] == t
        temps.append(t)
        w = V.make_variant(without, 2, i, origin=origin, path=path)
        assert w.drawn["oil_temperature_c"] is None
        assert "temperature_c" not in w.data.get("oil", {})
        # the temperature is drawn last: having it changes no other draw
        assert w.drawn["cylinders"] == v.drawn["cylinders"]
    assert len(set(temps)) == 10


def test_a_variant_the_plant_refuses_is_named(nominal):
    data, origin, path = nominal
    bad = copy.deepcopy(data)
    bad["cylinders"]["knuckle"]["deadband_out"] = 0.95  # beyond what a plant accepts (0.9)
    with pytest.raises(ConfigError, match="plant variant 4 of seed 9"):
        V.make_variant(bad, 9, 4, origin=origin, path=path)


def test_no_variants_is_refused():
    with pytest.raises(ValueError, match=">= 1"):
        V.make_variants(0, 1)
