# Path control with the differential adaptive feedforward of Paper B (thesis sec. 3.2):
# u = kp e + u_ff, u_ff = z+ v_ref (out-stroke) or z- v_ref (in-stroke), z+ and z- adapted
# by the MIT rule (Eq. 3.16, 3.19-3.22), gamma 200 s/m^3, from zero
# (Paper B). Set params.state_file to keep the learned gains across runs.
name: adaptive_mit
crane: crane_hmf2020k4.yaml
period_ms: 10
scheduler: {overrun_policy: skip, max_consecutive_overruns: 5, warmup_ticks: 100}
inputs: [x_slew, x_main, x_knuckle]
outputs: [u_slew, u_main, u_knuckle]
blocks:
  - name: path
    type: path_generator
    axes: [slew, main, knuckle]
  - for_each: [slew, main, knuckle]
    name: fb_<axis>
    type: position_feedback
    axis: <axis>
    connect: {x_ref: path.x_ref_<axis>, x: x_<axis>}
  - for_each: [slew, main, knuckle]
    name: aff_<axis>
    type: adaptive_feedforward
    params: {rule: mit, gamma: 200.0}
    connect: {v_ref: path.v_ref_<axis>, e: fb_<axis>.e}
  - for_each: [slew, main, knuckle]
    name: law_<axis>
    type: sum
    params: {weights: [1.0, 1.0]}
    connect: {x0: fb_<axis>.u, x1: aff_<axis>.u_ff}
  - for_each: [slew, main, knuckle]
    name: sat_<axis>
    type: saturation
    connect: {x: law_<axis>.y}
  - for_each: [slew, main, knuckle]
    name: deadband_<axis>
    type: deadband_continuous
    axis: <axis>
    params: {transition: 0.01}
    connect: {u: sat_<axis>.y}
    outputs: {u: u_<axis>}
