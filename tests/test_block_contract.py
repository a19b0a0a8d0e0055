"""The block contract (control_blocks/base.py): every chain block type declares its ports and
parameters once, on its class, and its state round-trips through get_state/set_state."""

import dataclasses
import json
import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from config import Section
from control_blocks.adaptive import AdaptiveGains, DifferentialAdaptiveFeedforward
from control_blocks.base import Block, Param
from control_blocks.path_generator import PathGeneratorState, PathState, TrapezoidalPathGenerator
from control_blocks.validation import ParameterError
from runtime.core.block_types import BLOCK_TYPES, BuildContext

TS = 0.01
AXES = ("slew", "main", "knuckle")
# parameters a type needs (the others default), chosen so every block has state to move
SAMPLE_PARAMS = {
    "sum": {"weights": [1.0, -0.5]},
    "low_pass": {"wf": 5.0},
    "path_generator": {"axes": list(AXES)},
    "anti_swing": {"ka": 5.0},
    "high_pass": {"tf": 3.0},
    "integrator": {"lower": -0.5, "upper": 0.5, "leak_tc": 3.0},
    "conditional_integrator": {"lower": -0.5, "upper": 0.5, "u_limit": 0.5},
    "differentiator": {"wf": 20.0},
    "adaptive_feedforward": {"gamma": 500.0, "z_out": 10.0, "z_in": 5.0},
    # the shipped chains' settings (config/controllers/deflection_static_dynamic.yaml,
    # anti_swing_3d_pf_lab.yaml)
    "tip_frequency_load": {"curve": "deflection/tip_frequency.yaml", "lead_s": 0.05},
    "deflection_gain_load": {"kpL_ref": -2.0e-7, "tau_ref": 38300.0},
    "valve_linearisation": {
        "table_out": [[0.02, 0.0427], [0.2, 0.2843]],
        "table_in": [[0.02, 0.0429], [0.2, 0.2677]],
    },
}
# a plausible value for each input port name (anti-swing needs positions on the crane)
PORT_VALUE = {"x_slew": 0.2, "x_main": 1.4, "x_knuckle": 1.7, "wire_length": 2.0}


def build(crane, type_name: str) -> Block:
    kind = BLOCK_TYPES[type_name]
    params = Section(SAMPLE_PARAMS.get(type_name, {}), "f", "params")
    return kind.build(params, "main" if kind.axis else None, BuildContext(ts=TS, crane=crane))


def inputs_for(block: Block, rng: np.random.Generator) -> list[float]:
    return [PORT_VALUE.get(p, 0.0) + 0.05 * rng.standard_normal() for p in block.inputs]


def run(block: Block, ticks: int, seed: int) -> bytes:
    """``ticks`` steps on seeded random inputs; the outputs as bytes (bit-exact, NaN too)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(ticks):
        r = block.step(*inputs_for(block, rng))
        out.extend(r if len(block.outputs) > 1 else (r,))
    return struct.pack(f"{len(out)}d", *out)


def same(a, b) -> bool:
    """Equal states, NaN equal to NaN (a filter's 'no previous input' is NaN)."""
    return repr(a) == repr(b)


@pytest.mark.parametrize("type_name", sorted(BLOCK_TYPES))
def test_every_type_builds_a_block_of_its_declaring_class(crane, type_name):
    kind = BLOCK_TYPES[type_name]
    block = build(crane, type_name)
    assert type(block) is kind.cls and isinstance(block, Block)
    assert kind.params == tuple(p.name for p in kind.cls.parameters)  # the one declaration
    assert set(block.tunable) <= set(kind.params)
    assert block.inputs and block.outputs
    assert all(isinstance(p, str) for p in (*block.inputs, *block.outputs))


@settings(max_examples=25, deadline=None)
@given(
    type_name=st.sampled_from(sorted(BLOCK_TYPES)),
    before=st.integers(0, 200),
    after=st.integers(1, 100),
    seed=st.integers(0, 2**16),
)
def test_state_round_trips_bit_for_bit(crane, type_name, before, after, seed):
    """Run, capture, run on; restore (into the same block and into a fresh one) and the same
    inputs give the same outputs to the last bit."""
    block = build(crane, type_name)
    if isinstance(block, TrapezoidalPathGenerator):
        block.start([[0.3, 1.45, 1.75], [0.1, 1.35, 1.85]], start=[0.2, 1.4, 1.7])
    run(block, before, seed)
    state = block.get_state()
    hash(state)  # immutable: the snapshot cannot change under the chain's feet
    first = run(block, after, seed + 1)
    block.set_state(state)
    assert same(block.get_state(), state)
    assert run(block, after, seed + 1) == first
    fresh = build(crane, type_name)
    fresh.set_state(state)
    assert run(fresh, after, seed + 1) == first


@pytest.mark.parametrize("type_name", sorted(BLOCK_TYPES))
def test_reset_returns_to_the_state_after_construction(crane, type_name):
    block = build(crane, type_name)
    initial = block.get_state()
    if isinstance(block, TrapezoidalPathGenerator):
        block.start([[0.3, 1.45, 1.75]], start=[0.2, 1.4, 1.7])
    run(block, 50, 3)
    block.reset()
    after = block.get_state()
    if isinstance(block, TrapezoidalPathGenerator):
        # the path is forgotten; its last references stay until the next step, which
        # follows the measured position
        assert after.out != initial.out
        assert same(dataclasses.replace(after, out=initial.out), initial)
        assert block.step(0.2, 1.4, 1.7) == [0.2, 1.4, 1.7, 0.0, 0.0, 0.0]
        return
    assert same(after, initial)


STATELESS = ("position_feedforward", "position_feedback", "deadband", "deadband_continuous")


@pytest.mark.parametrize("type_name", [*STATELESS, "sum", "saturation", "anti_swing"])
def test_stateless_blocks_have_the_empty_state(crane, type_name):
    block = build(crane, type_name)
    run(block, 10, 1)
    assert block.get_state() == ()
    with pytest.raises(ValueError, match="keeps no state"):
        block.set_state((1.0,))


def test_integrators_keep_their_state_and_the_hold():
    from control_blocks.integrators import BackwardEulerIntegrator, ConditionalIntegrator

    integ = BackwardEulerIntegrator(TS, leak_tc=3.0)
    integ.step(1.0)
    integ.hold = True
    state = integ.get_state()
    assert state == (integ.y, True)
    other = BackwardEulerIntegrator(TS, leak_tc=3.0)
    other.set_state(state)
    assert other.step(5.0) == integ.y  # held, like the one it came from
    cond = ConditionalIntegrator(TS, u_limit=0.9)
    cond.step(1.0, 0.0)
    assert cond.get_state() == (TS,)  # the hold follows u_out each tick: not state


def test_path_generator_round_trips_its_whole_path_and_phase(crane):
    """Captured while running and while stopping, the path goes on the same in a fresh
    generator: the same segments, the same place on them, the same stop."""
    points = [[0.3, 1.45, 1.75], [0.1, 1.35, 1.85], [0.0, 1.3, 1.9]]
    gen = TrapezoidalPathGenerator(TS, crane.axes(AXES))
    gen.start(points, start=[0.0, 1.3, 1.9])
    for _ in range(1234):
        gen.step(0.0, 1.3, 1.9)
    running = gen.get_state()
    assert running.mode is PathState.RUNNING and len(running.segments) == 3
    assert running.seg_index == gen.segment_index and running.seg_index > 0
    twin = TrapezoidalPathGenerator(TS, crane.axes(AXES))
    twin.set_state(running)
    assert (twin.progress, twin.remaining_s, twin.segment_index) == (
        gen.progress,
        gen.remaining_s,
        gen.segment_index,
    )
    for _ in range(300):
        assert twin.step(0.0, 1.3, 1.9) == gen.step(0.0, 1.3, 1.9)
    gen.stop()
    gen.step(0.0, 1.3, 1.9)
    stopping = gen.get_state()
    assert stopping.mode is PathState.STOPPING
    twin.set_state(stopping)
    while gen.state is not PathState.IDLE:
        assert twin.step(0.0, 1.3, 1.9) == gen.step(0.0, 1.3, 1.9)
    assert twin.state is PathState.IDLE
    held = gen.reference_positions()
    assert twin.reference_positions() == held  # after the stop both hold where they stopped


def test_path_generator_refuses_the_state_of_another_shape(crane):
    gen = TrapezoidalPathGenerator(TS, crane.axes(AXES))
    small = TrapezoidalPathGenerator(TS, crane.axes(("main",)))
    with pytest.raises(ValueError, match="3 axes"):
        gen.set_state(small.get_state())
    assert isinstance(gen.get_state(), PathGeneratorState)


def test_learned_gains_are_the_state_and_the_saved_file(tmp_path):
    """The adaptive feedforward's gains are its state; saving and loading the state file go
    through the same contract, and gains off the limits are refused, changing nothing."""
    b = DifferentialAdaptiveFeedforward(TS, gamma=500.0, z_out=10.0, z_in=5.0, z_max=50.0)
    for _ in range(200):
        b.step(0.02, 0.01)
    state = b.get_state()
    assert state == AdaptiveGains(z_out=b.gains()["z_out"], z_in=5.0) and state.z_out > 10.0
    f = tmp_path / "gains.json"
    b.save(f)
    assert json.loads(f.read_text()) == {"rule": "mit", "z_out": state.z_out, "z_in": 5.0}
    fresh = DifferentialAdaptiveFeedforward(TS, z_max=50.0)
    fresh.load(f)
    assert fresh.get_state() == state
    with pytest.raises(ValueError, match=r"z_in = 60\.0 is outside \[0\.0, 50\.0\]"):
        fresh.set_state(AdaptiveGains(z_out=1.0, z_in=60.0))
    assert fresh.get_state() == state
    f.write_text("{}")
    with pytest.raises(ValueError, match="not a saved DifferentialAdaptiveFeedforward state"):
        fresh.load(f)


def test_only_declared_tunable_parameters_change_and_are_checked(crane):
    pff = build(crane, "position_feedforward")
    assert pff.tunable == ("kp", "kff_out", "kff_in", "u_max")
    pff.set_parameter("kp", 6)
    assert pff.get_parameter("kp") == 6.0
    with pytest.raises(ParameterError, match="'u_max' must be in"):
        pff.set_parameter("u_max", 2.0)
    low = build(crane, "low_pass")
    with pytest.raises(ValueError, match="'wf' of LowPass is not tunable"):
        low.set_parameter("wf", 1.0)
    with pytest.raises(ValueError, match="no parameter 'nope'"):
        low.get_parameter("nope")


def test_a_declaration_names_each_parameter_once():
    with pytest.raises(TypeError, match="declared twice"):

        class Twice(Block):
            parameters = (Param("k"), Param("k"))

            def step(self, x: float) -> float:
                return x

    assert math.isinf(Param("k").hi)
