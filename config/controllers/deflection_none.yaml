# Paper F's path control with the telescope as the fourth actuator and no deflection
# compensation: the reference of crane reproduce F1 (the runs "without compensation").
# Trapezoidal path generator for slew, main, knuckle and telescope (Eq. 3.4-3.13) -> position
# feedback + velocity feedforward (Eq. 3.14) with the laboratory gains of Paper F Table 7 ->
# continuous deadband compensation (Paper F Eq. 66) with the crane file's deadbands (Paper A
# Table 5; the telescope's 0.33 is Paper F Table 6).
#
# The transition u~ is 0.002, not the seed's 0.01: below u~ the compensated command stays
# inside the valve's deadband, so a P loop on an integrating cylinder comes to rest anywhere
# within |e| < u~ / kp of its reference. With 0.01 that is 0.67 mm of main and 0.5 mm of
# knuckle cylinder, about 5 mm each at the tip: as much as the seed's residual (5.7 mm) and
# scattered from run to run (measured 10-15 mm of the tip's static z error with 0.01, 2-7 mm
# with 0.002). The sensors' noise times kp stays far inside the deadband either way.
name: deflection_none
crane: crane_hmf2020k4.yaml
period_ms: 10
scheduler: {overrun_policy: skip, max_consecutive_overruns: 5, warmup_ticks: 100}
inputs: [x_slew, x_main, x_knuckle, x_telescope]
outputs: [u_slew, u_main, u_knuckle, u_telescope]
blocks:
  - name: path
    type: path_generator
    axes: [slew, main, knuckle, telescope]
  - {name: pff_slew, type: position_feedforward, axis: slew, connect: {x_ref: path.x_ref_slew, v_ref: path.v_ref_slew, x: x_slew}}
  # Paper F Table 7: kp 15 / 20 / 2 1/m, kff as in the crane file (30.16 / 18.37, 26.51 /
  # 14.72, 3.33 / 3.7 s/m)
  - {name: pff_main, type: position_feedforward, axis: main, params: {kp: 15.0}, connect: {x_ref: path.x_ref_main, v_ref: path.v_ref_main, x: x_main}}
  - {name: pff_knuckle, type: position_feedforward, axis: knuckle, params: {kp: 20.0}, connect: {x_ref: path.x_ref_knuckle, v_ref: path.v_ref_knuckle, x: x_knuckle}}
  # telescope kff_in 2.5 s/m, not the crane file's 3.7 (Paper F Table 7, the laboratory's four
  # cylinders in their recirculating circuit): the emulator's one equivalent cylinder has
  # A_b / Qmax = 0.00167 m^2 / 40 l/min = 2.5 s/m, and 3.7 overdrives its in-stroke by 48 %
  # (a 48 mm lag on this path's retraction with kp 2, measured)
  - {name: pff_telescope, type: position_feedforward, axis: telescope, params: {kp: 2.0, kff_in: 2.5}, connect: {x_ref: path.x_ref_telescope, v_ref: path.v_ref_telescope, x: x_telescope}}
  - for_each: [slew, main, knuckle, telescope]
    name: deadband_<axis>
    type: deadband_continuous
    axis: <axis>
    params: {transition: 0.002}
    connect: {u: pff_<axis>.u}
    outputs: {u: u_<axis>}
