# Point-to-point path control in actuator space (thesis sec. 3.1, Paper A):
# trapezoidal path generator (Eq. 3.4-3.13) -> position feedback + velocity feedforward
# (Eq. 3.14) -> continuous deadband compensation (Paper E Eq. 82) -> valve command.
# Gains and deadbands default to the crane file's values (Table 3.2, Paper C Table 5,
# Paper A Table 5); a key under `params:` overrides them for this chain.
name: path_p_ff
crane: crane_hmf2020k4.yaml
period_ms: 10
scheduler:
  overrun_policy: skip            # skip | catch_up
  max_consecutive_overruns: 5     # then the valves go neutral (safe state)
  warmup_ticks: 100               # left out of the timing statistics
rt:
  enabled: false                  # true on the target: SCHED_FIFO, mlockall, affinity
  priority: 80
  lock_memory: true
  cpus: []
inputs: [x_slew, x_main, x_knuckle]     # measured actuator positions (rad, m, m)
outputs: [u_slew, u_main, u_knuckle]    # valve spool commands, -1..1
blocks:
  - name: path
    type: path_generator
    axes: [slew, main, knuckle]
  - for_each: [slew, main, knuckle]
    name: pff_<axis>
    type: position_feedforward
    axis: <axis>
    connect: {x_ref: path.x_ref_<axis>, v_ref: path.v_ref_<axis>, x: x_<axis>}
  - for_each: [slew, main, knuckle]
    name: deadband_<axis>
    type: deadband_continuous
    axis: <axis>
    params: {transition: 0.01}
    connect: {u: pff_<axis>.u}
    outputs: {u: u_<axis>}
