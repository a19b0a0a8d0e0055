"""Chain configs: built from YAML, every error names the file and the key."""

import copy

import pytest
import yaml

from config import ConfigError
from runtime.core.chain import Chain, load_controller
from runtime.core.scheduler import OverrunPolicy


@pytest.fixture
def base(path_cfg_file):
    return yaml.safe_load(path_cfg_file.read_text())


def write(tmp_path, data, name="ctrl.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p


def test_shipped_chain_loads_with_its_order_and_connections(path_cfg_file):
    cfg = load_controller(path_cfg_file)
    chain = Chain(cfg)
    assert [n.name for n in chain.nodes] == [
        "path",
        "pff_slew",
        "pff_main",
        "pff_knuckle",
        "deadband_slew",
        "deadband_main",
        "deadband_knuckle",
    ]
    assert cfg.scheduler.period_ns == 10_000_000
    assert cfg.scheduler.overrun_policy is OverrunPolicy.SKIP
    # gains default to the crane file (Table 3.2, Paper C Table 5)
    assert chain.block("pff_main").kp == 4.72 and chain.block("pff_main").kff_in == 18.37
    assert chain.block("deadband_knuckle").u_in == -0.31


def test_chain_computes_the_control_law_in_order(path_cfg_file):
    chain = Chain(load_controller(path_cfg_file))
    chain.step([0.0, 1.30, 1.90])  # idle: the reference follows the sensors, no command
    assert chain.outputs == [0.0, 0.0, 0.0]
    chain.block("path").start([[0.5, 1.45, 1.75]], start=[0.0, 1.30, 1.90])
    for _ in range(300):
        out = chain.step([0.0, 1.30, 1.90])  # crane not moving: the error grows
    u = chain.signal("pff_main.u")
    expected = (
        chain.signal("path.v_ref_main") * 30.16 + (chain.signal("path.x_ref_main") - 1.30) * 4.72
    )
    assert u == pytest.approx(expected)
    assert out[1] == pytest.approx(0.24 + 0.76 * u)  # deadband compensation after the law


@pytest.mark.parametrize(
    "mutate, key, message",
    [
        (
            lambda d: d["blocks"][1].update(type="pid"),
            "blocks[1][slew].type",
            "unknown block type 'pid'",
        ),
        (
            lambda d: d["blocks"][1]["connect"].update(x="x_nowhere"),
            "blocks[1][slew].connect.x",
            "unknown signal 'x_nowhere'",
        ),
        (lambda d: d["blocks"][1].update(params={"kp": -3}), "blocks[1][slew].params", "'kp'"),
        (
            lambda d: d["blocks"][2].update(params={"transition": 0.7}),
            "blocks[2][slew].params",
            "'transition'",
        ),
        (lambda d: d.update(period_ms="ten"), "period_ms", "expected a number"),
        (
            lambda d: d["scheduler"].update(overrun_policy="sometimes"),
            "scheduler.overrun_policy",
            "skip, catch_up",
        ),
        (
            lambda d: d.update(outputs=["u_slew", "u_boom"]),
            "outputs",
            "'u_boom' is produced by no block",
        ),
        (
            lambda d: d["blocks"][0].update(axes=["slew", "jib"]),
            "blocks[0].params.axes",
            "unknown actuator 'jib'",
        ),
        (lambda d: d.update(colour="red"), "colour", "unknown key"),
        (
            lambda d: d["blocks"][1].update(axis="jib"),
            "blocks[1][slew].params.axis",
            "unknown actuator 'jib'",
        ),
        (
            lambda d: d["blocks"][1]["connect"].update(x="u_boom@prev"),
            "blocks[1][slew].connect.x",
            "'u_boom@prev' delays an unknown signal 'u_boom'",
        ),
        (
            lambda d: d["blocks"][2].update(outputs={"u": "u_<axis>@prev"}),
            "blocks[2][slew].outputs.u",
            "may not contain '@'",
        ),
        (
            lambda d: d.update(inputs=["x_slew@prev", "x_main", "x_knuckle"]),
            "inputs",
            "may not contain '@'",
        ),
    ],
)
def test_malformed_config_refuses_to_load_naming_file_and_key(tmp_path, base, mutate, key, message):
    data = copy.deepcopy(base)
    mutate(data)
    p = write(tmp_path, data)
    with pytest.raises(ConfigError) as err:
        load_controller(p)
    text = str(err.value)
    assert text.startswith(f"{p}: {key}:"), text
    assert message in text


def test_yaml_syntax_error_names_the_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("name: x\nblocks:\n  - {name: a, type: [\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: line \d+, column \d+: invalid YAML"):
        load_controller(p)


def test_parameter_change_is_validated_and_applied_only_when_asked(path_cfg_file):
    chain = Chain(load_controller(path_cfg_file))
    with pytest.raises(ValueError, match=r"'kp' must be in"):
        chain.prepare_parameter("pff_main", "kp", -1.0)
    with pytest.raises(ValueError, match="not tunable"):
        chain.prepare_parameter("path", "axes", [])
    with pytest.raises(ValueError, match="unknown block 'nope'"):
        chain.prepare_parameter("nope", "kp", 1.0)
    apply = chain.prepare_parameter("pff_main", "kp", 6.0)
    assert chain.block("pff_main").kp == 4.72  # nothing changes until the tick boundary
    apply()
    assert chain.block("pff_main").kp == 6.0


def test_per_block_timing_excludes_warm_up(path_cfg_file):
    cfg = load_controller(path_cfg_file)
    chain = Chain(cfg, profile=True)
    for _ in range(cfg.scheduler.warmup_ticks + 50):
        chain.step([0.0, 1.3, 1.9])
    timing = chain.block_timing()
    assert set(timing) == {n.name for n in chain.nodes}
    assert all(t["count"] == 50 for t in timing.values())
    assert all(t["max_us"] >= t["p99_us"] >= t["p50_us"] > 0 for t in timing.values())


def test_prev_reference_is_the_signal_one_tick_late(tmp_path):
    """``x@prev`` closes a loop back to an earlier block: the value of the tick before (0.0
    in the first), even when x is computed later in the same chain."""
    data = {
        "name": "delay",
        "inputs": ["x_slew"],  # inputs must be sensor signals
        "outputs": ["total.y"],
        "blocks": [
            # total = x + (total of the tick before): a running sum through the delay
            {
                "name": "total",
                "type": "sum",
                "params": {"weights": [1.0, 1.0]},
                "connect": {"x0": "x_slew", "x1": "total.y@prev"},
            },
            {
                "name": "late",
                "type": "sum",
                "params": {"weights": [1.0]},
                "connect": {"x0": "x_slew@prev"},
            },
        ],
    }
    chain = Chain(load_controller(write(tmp_path, data)))
    seen = []
    for x in (1.0, 2.0, 3.0, 4.0):
        chain.step([x])
        seen.append((chain.signal("total.y"), chain.signal("late.y")))
    assert seen == [(1.0, 0.0), (3.0, 1.0), (6.0, 2.0), (10.0, 3.0)]
    chain.reset()
    chain.step([5.0])
    assert (chain.signal("total.y"), chain.signal("late.y")) == (5.0, 0.0)
