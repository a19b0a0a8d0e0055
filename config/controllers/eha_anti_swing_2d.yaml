# Paper D's load case (sec. 8): the 2D anti-swing of Paper C with the main and knuckle
# cylinders on electro-hydrostatic actuators (plant "eha"); the slew stays on its valve and
# is held, as in anti_swing_2d. Path, anti-swing and its offsets are anti_swing_2d's, so the
# comparison differs only in the actuators. Run: crane sim config/paths/reproduce_c1.yaml
# --plant eha --controller eha_anti_swing_2d --out runs/eha
name: eha_anti_swing_2d
crane: crane_hmf2020k4.yaml
period_ms: 10
scheduler: {overrun_policy: skip, max_consecutive_overruns: 5, warmup_ticks: 100}
inputs: [x_slew, x_main, x_knuckle, alpha, beta, wire_length, p_slew_a, p_slew_b,
         p_main_a, p_main_b, p_knuckle_a, p_knuckle_b]
# u_main, u_knuckle: each drive's speed set-point (share of its maximum speed);
# lh_main, lh_knuckle: open the load-holding poppets (1) or not (0)
outputs: [u_slew, u_main, u_knuckle, lh_main, lh_knuckle]
blocks:
  - name: path
    type: path_generator
    axes: [slew, main, knuckle]
  - {name: hp_alpha, type: high_pass, params: {tf: 3.0}, connect: {x: alpha}}
  - {name: hp_beta, type: high_pass, params: {tf: 3.0}, connect: {x: beta}}
  - name: swing
    type: anti_swing
    params: {ka: 5.0, planar: true, x_t: 2.0}
    connect: {alpha: hp_alpha.y, beta: hp_beta.y}
  - for_each: [slew, main, knuckle]
    name: v_<axis>
    type: sum
    params: {weights: [1.0, 1.0]}
    connect: {x0: path.v_ref_<axis>, x1: swing.v_<axis>}
  - for_each: [slew, main, knuckle]
    name: as_pos_<axis>
    type: conditional_integrator
    params: {lower: -0.03, upper: 0.03}
    connect: {u: swing.v_<axis>, u_out: u_<axis>@prev}
  - for_each: [slew, main, knuckle]
    name: xr_<axis>
    type: sum
    params: {weights: [1.0, 1.0]}
    connect: {x0: path.x_ref_<axis>, x1: as_pos_<axis>.y}
  - {name: pff_slew, type: position_feedforward, axis: slew, params: {kp: 1.0}, connect: {x_ref: xr_slew.y, v_ref: v_slew.y, x: x_slew}}
  - {name: deadband_slew, type: deadband_continuous, axis: slew, connect: {u: pff_slew.u}, outputs: {u: u_slew}}
  # Eq. 10: the poppets open while the path moves the axis or its error exceeds 0.1 mm
  # (v_ref: the path's own rate, exactly 0 at rest; the anti-swing's never is)
  - for_each: [main, knuckle]
    name: lh_<axis>
    type: load_holding
    params: {e_open: 1.0e-4}
    connect: {x_ref: xr_<axis>.y, x: x_<axis>, v_ref: path.v_ref_<axis>}
    outputs: {lh: lh_<axis>}
  # Eq. 6-9 with Paper D Table 6: kp 5 1/s, kpf 0.001 m/(bar s), wpf 5.32 rad/s; cylinders
  # Paper D Table 2; pump 18 cm^3/rev (Table 5); the drive's 3000 rpm limit (plant eha.yaml)
  - name: eha_main
    type: eha_speed
    params: {kp: 5.0, kpf: 0.001, wpf: 5.32, piston_diameter: 0.160, rod_diameter: 0.100,
             displacement_cc: 18.0, max_speed_rpm: 3000.0}
    connect: {x_ref: xr_main.y, v_ref: v_main.y, x: x_main, p_a: p_main_a, p_b: p_main_b, lh: lh_main}
    outputs: {u: u_main}
  - name: eha_knuckle
    type: eha_speed
    params: {kp: 5.0, kpf: 0.001, wpf: 5.32, piston_diameter: 0.150, rod_diameter: 0.100,
             displacement_cc: 18.0, max_speed_rpm: 3000.0}
    connect: {x_ref: xr_knuckle.y, v_ref: v_knuckle.y, x: x_knuckle, p_a: p_knuckle_a, p_b: p_knuckle_b, lh: lh_knuckle}
    outputs: {u: u_knuckle}
