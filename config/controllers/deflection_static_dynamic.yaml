# Paper F's static and dynamic deflection compensation. Static: as deflection_static.
# Dynamic (Paper F sec. 4, Eq. 52-62): the main cylinder's load pressure (Eq. 52) through the
# critically damped band-pass centred on the tip's eigenfrequency at this telescope extension
# (Eq. 55-62; the curve identified by `crane deflection identify`,
# config/deflection/tip_frequency.yaml), times -kpL, added to the main valve command
# (u_comp = kpL p_L G_BP(s), Eq. 57): the main cylinder yields to the oscillating part of its
# load, which takes energy out of the flex mode. The band-pass passes nothing at standstill,
# so the static compensation is untouched.
#
# The static part, as in deflection_static: the 4-actuator path control of deflection_none:
# the path's main and knuckle references are moved so the deflected tip lands where the rigid
# kinematics puts the path (Paper F sec. 3.7, Fig. 14; control_blocks/deflection.py). The
# network (config/deflection/static_nn.yaml, `crane deflection train`) estimates the
# deflection from the knuckle boom's angle, the telescope and the knuckle's load torque, which
# comes from its chamber pressures (load pressure, Eq. 52), low-passed so the estimate follows
# the load and not the tip's oscillation (the flex mode lies at 6-12 rad/s).
name: deflection_static_dynamic
crane: crane_hmf2020k4.yaml
period_ms: 10
scheduler: {overrun_policy: skip, max_consecutive_overruns: 5, warmup_ticks: 100}
inputs: [x_slew, x_main, x_knuckle, x_telescope, p_main_a, p_main_b, p_knuckle_a, p_knuckle_b]
outputs: [u_slew, u_main, u_knuckle, u_telescope]
blocks:
  - name: path
    type: path_generator
    axes: [slew, main, knuckle, telescope]
  - {name: pl_knuckle, type: load_pressure, axis: knuckle, connect: {p_a: p_knuckle_a, p_b: p_knuckle_b}}
  - {name: pl_knuckle_lp, type: low_pass, params: {wf: 2.0}, connect: {x: pl_knuckle.p_load}}
  - name: defl
    type: deflection_static
    params: {weights: deflection/static_nn.yaml}
    connect:
      x_ref_main: path.x_ref_main
      x_ref_knuckle: path.x_ref_knuckle
      x_ref_telescope: path.x_ref_telescope
      x_knuckle: x_knuckle
      p_load_knuckle: pl_knuckle_lp.y
  - {name: pff_slew, type: position_feedforward, axis: slew, connect: {x_ref: path.x_ref_slew, v_ref: path.v_ref_slew, x: x_slew}}
  # Paper F Table 7 gains, as deflection_none (which says why the telescope's kff_in is 2.5
  # and the deadbands' transition 0.002)
  - {name: pff_main, type: position_feedforward, axis: main, params: {kp: 15.0}, connect: {x_ref: defl.x_ref_main, v_ref: path.v_ref_main, x: x_main}}
  - {name: pff_knuckle, type: position_feedforward, axis: knuckle, params: {kp: 20.0}, connect: {x_ref: defl.x_ref_knuckle, v_ref: path.v_ref_knuckle, x: x_knuckle}}
  - {name: pff_telescope, type: position_feedforward, axis: telescope, params: {kp: 2.0, kff_in: 2.5}, connect: {x_ref: path.x_ref_telescope, v_ref: path.v_ref_telescope, x: x_telescope}}
  # the dynamic compensator on the main cylinder
  - {name: pl_main, type: load_pressure, axis: main, connect: {p_a: p_main_a, p_b: p_main_b}}
  - {name: tip_w, type: tip_frequency, params: {curve: deflection/tip_frequency.yaml}, connect: {x_t: x_telescope}}
  - {name: bp_main, type: band_pass_adaptive, params: {wf_min: 2.0, wf_max: 30.0}, connect: {x: pl_main.p_load, wf: tip_w.wf}}
  # kpL = 0.02 1/bar (Paper F Table 7) = 2e-7 1/Pa (pressures are in Pa), with the minus sign
  # that makes the cylinder yield to its load: the seed's main cylinder is ours (D 160 / d 100,
  # 40 l/min), so its gain carries over. The other sign excites the mode (measured).
  - {name: u_main_comp, type: sum, params: {weights: [1.0, -2.0e-7]}, connect: {x0: pff_main.u, x1: bp_main.y}}
  - {name: deadband_main, type: deadband_continuous, axis: main, params: {transition: 0.002}, connect: {u: u_main_comp.y}, outputs: {u: u_main}}
  - for_each: [slew, knuckle, telescope]
    name: deadband_<axis>
    type: deadband_continuous
    axis: <axis>
    params: {transition: 0.002}
    connect: {u: pff_<axis>.u}
    outputs: {u: u_<axis>}
