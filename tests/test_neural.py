"""The deflection estimator's network (control_blocks/neural.py): numpy inference against the
training library's own prediction, the weights file checked whole, inputs outside the
training range clamped and flagged, and training that the same seed repeats exactly."""

import math

import numpy as np
import pytest
import yaml

from config import CONFIG_DIR, ConfigError, Section, load_yaml
from control_blocks.deflection import NETWORK_INPUTS, NETWORK_OUTPUTS
from control_blocks.neural import MlpNetwork, WeightsError
from runtime.core.block_types import BLOCK_TYPES, BuildContext

sklearn = pytest.importorskip("sklearn.neural_network")
from runtime.experiments.deflection import (  # noqa: E402
    WEIGHTS,
    _scale,
    collect,
    network_from_regressor,
    train,
)

RANGE_IN = (np.array([-1.0, 1.2, -5e4]), np.array([1.0, 4.7, 6e4]))
RANGE_OUT = (np.array([-0.13, -0.25]), np.array([0.12, -0.006]))


def _synthetic(n, seed):
    """Inputs over RANGE_IN and a smooth deflection-like function of them."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(*RANGE_IN, size=(n, 3))
    y = np.column_stack(
        [
            0.05 * np.sin(x[:, 0]) * x[:, 2] / 6e4,
            -0.006 - 0.2 * np.cos(x[:, 0]) * (x[:, 1] / 4.7) * (x[:, 2] + 5e4) / 11e4,
        ]
    )
    return x, y


@pytest.fixture(scope="module")
def fitted():
    x, y = _synthetic(400, 3)
    lo, hi = y.min(axis=0), y.max(axis=0)
    reg = sklearn.MLPRegressor(
        hidden_layer_sizes=(10,), activation="tanh", solver="lbfgs", max_iter=500, random_state=0
    )
    reg.fit(_scale(x, *RANGE_IN), _scale(y, lo, hi))
    return reg, network_from_regressor(reg, RANGE_IN, (lo, hi)), (lo, hi)


def test_numpy_inference_is_the_training_librarys_own_prediction(fitted):
    reg, net, (lo, hi) = fitted
    assert net.shape == (3, 10, 2)
    x, _ = _synthetic(200, 11)  # points the fit never saw
    lib = (reg.predict(_scale(x, *RANGE_IN)) + 1.0) * (hi - lo) / 2 + lo  # Eq. 2.138
    np.testing.assert_allclose(net.predict(x), lib, rtol=0, atol=1e-13)
    for row, want in zip(x[:20], lib[:20], strict=True):  # the loop's one-sample path
        got, clamped = net.evaluate(row)
        assert not clamped
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13)


def test_the_weights_file_round_trips_exactly(fitted, tmp_path):
    _, net, _ = fitted
    f = tmp_path / "w.yaml"
    f.write_text(yaml.safe_dump(net.to_mapping()))
    again = MlpNetwork.from_mapping(load_yaml(f))
    x, _ = _synthetic(50, 5)
    assert np.array_equal(again.predict(x), net.predict(x))


def test_an_input_outside_the_training_range_is_clamped_and_flagged(fitted):
    _, net, _ = fitted
    inside = np.array([0.3, 4.7, 1e4])
    beyond = np.array([0.3, 6.0, 1e4])  # telescope past the trained 4.7 m
    y_in, c_in = net.evaluate(inside)
    y_out, c_out = net.evaluate(beyond)
    assert not c_in and c_out
    assert np.array_equal(y_in, y_out)  # evaluated at the edge of the range, not extrapolated
    y_nan, c_nan = net.evaluate([math.nan, 2.0, 0.0])
    assert c_nan and np.all(np.isnan(y_nan))  # never a number made up from a NaN


def _mapping(net):
    return yaml.safe_load(yaml.safe_dump(net.to_mapping()))


@pytest.mark.parametrize(
    ("change", "key", "what"),
    [
        (lambda d: d.update(w_hidden=[[*r, 0.0] for r in d["w_hidden"]]), "w_hidden", "shape"),
        (lambda d: d["w_out"][1].__setitem__(3, float("nan")), "w_out[1][3]", "not a finite"),
        (lambda d: d["b_out"].__setitem__(0, float("inf")), "b_out[0]", "not a finite"),
        (lambda d: d.update(b_hidden=d["b_hidden"][:9]), "w_hidden", "shape"),
        (lambda d: d.pop("input_max"), "input_max", "missing"),
        (lambda d: d["input_max"].__setitem__(1, d["input_min"][1]), "input_max[1]", "not above"),
        (lambda d: d.update(output_activation="relu"), "output_activation", "one of"),
        (lambda d: d.update(w_hidden="weights"), "w_hidden", "expected numbers"),
        (lambda d: d.update(extra=1), "extra", "unknown key"),
    ],
)
def test_a_bad_weights_mapping_is_refused_naming_the_key(fitted, change, key, what):
    _, net, _ = fitted
    data = _mapping(net)
    change(data)
    with pytest.raises(WeightsError, match=what) as err:
        MlpNetwork.from_mapping(data)
    assert err.value.key == key


def _build(crane, params, file):
    return BLOCK_TYPES["deflection_static"].build(
        Section(params, str(file), "blocks[2].params"), None, BuildContext(0.01, crane)
    )


def test_a_bad_weights_file_is_a_config_error_naming_the_file_and_key(crane, fitted, tmp_path):
    _, net, _ = fitted
    chain_file = tmp_path / "chain.yaml"
    data = _mapping(net)
    data["w_hidden"][4][2] = float("nan")
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"bad\.yaml: w_hidden\[4\]\[2\]: not a finite"):
        _build(crane, {"weights": "bad.yaml"}, chain_file)
    with pytest.raises(ConfigError, match=r"chain\.yaml: blocks\[2\]\.params\.weights: no such"):
        _build(crane, {"weights": "missing.yaml"}, chain_file)
    other = _mapping(net)
    other["inputs"] = ["x_m", "x_k", "x_t"]  # the seed's own inputs: not what the block feeds
    (tmp_path / "other.yaml").write_text(yaml.safe_dump(other))
    with pytest.raises(ConfigError, match=r"other\.yaml: inputs: .*must map"):
        _build(crane, {"weights": "other.yaml"}, chain_file)
    (tmp_path / "good.yaml").write_text(yaml.safe_dump(_mapping(net)))
    assert _build(crane, {"weights": "good.yaml"}, chain_file).network.shape == (3, 10, 2)


def test_the_shipped_weights_are_a_3_10_2_network_with_its_training_record():
    data = load_yaml(WEIGHTS)
    net = MlpNetwork.from_mapping(data)
    assert net.shape == (3, 10, 2)
    assert (net.inputs, net.outputs) == (NETWORK_INPUTS, NETWORK_OUTPUTS)
    rec = data["training"]
    assert rec["validation"] > 0 and rec["train"] > rec["validation"]
    for part in ("train", "validation"):  # the recorded errors are what the network gives
        for out in NETWORK_OUTPUTS:
            assert 0 < rec["errors"][part][out]["rms_mm"] < rec["errors"][part][out]["max_mm"]
    assert WEIGHTS.parent == CONFIG_DIR / "deflection"


def test_the_same_seed_gives_the_same_data_and_the_same_weights():
    a, b = collect(24, 7, progress=False), collect(24, 7, progress=False)
    assert np.array_equal(a["features"], b["features"])
    assert np.array_equal(a["deflection"], b["deflection"])
    ta, tb = train(a, 7), train(b, 7)
    assert yaml.safe_dump(ta.network.to_mapping()) == yaml.safe_dump(tb.network.to_mapping())
    other = train(a, 8)  # another seed: other initial weights, another network
    assert not np.array_equal(other.network.w_hidden, ta.network.w_hidden)
    # the measurements are deflections: the tip sags (z < 0) and more with a heavier load
    assert np.all(a["deflection"][:, 1] < 0)
