# The runtime service against the emulator in the same process, in real time (sim backend).
controller: ../controllers/path_p_ff.yaml
crane_id: hmf1
clock: realtime          # realtime | simulated (lockstep, as fast as the CPU allows)
hal:
  backend: sim
  sim:
    payload_mass: 62.5
    wire_length: 2.0
    pose: {slew: 0.0, main: 1.30, knuckle: 1.90, telescope: 2.0}
