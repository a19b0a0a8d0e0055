# Paper F's static deflection compensation on the 4-actuator path control of deflection_none:
# the path's main and knuckle references are moved so the deflected tip lands where the rigid
# kinematics puts the path (Paper F sec. 3.7, Fig. 14; control_blocks/deflection.py). The
# network (config/deflection/static_nn.yaml, `crane deflection train`) estimates the
# deflection from the knuckle boom's angle, the telescope and the knuckle's load torque, which
# comes from its chamber pressures (load pressure, Eq. 52), low-passed so the estimate follows
# the load and not the tip's oscillation (the flex mode lies at 6-12 rad/s).
name: deflection_static
crane: crane_hmf2020k4.yaml
period_ms: 10
scheduler: {overrun_policy: skip, max_consecutive_overruns: 5, warmup_ticks: 100}
inputs: [x_slew, x_main, x_knuckle, x_telescope, p_knuckle_a, p_knuckle_b]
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
  - for_each: [slew, main, knuckle, telescope]
    name: deadband_<axis>
    type: deadband_continuous
    axis: <axis>
    params: {transition: 0.002}
    connect: {u: pff_<axis>.u}
    outputs: {u: u_<axis>}
