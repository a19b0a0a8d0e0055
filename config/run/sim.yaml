# The runtime service against the emulator in the same process, in real time (sim backend).
controller: ../controllers/path_p_ff.yaml
crane_id: hmf1
clock: realtime          # realtime | simulated (lockstep, as fast as the CPU allows)
hal:
  backend: sim
  sim:
    # the emulated plant: a name in config/emulator/ (nominal, lab) or a plant YAML file,
    # relative to this file; nominal when left out
    plant: nominal
    payload_mass: 62.5
    wire_length: 2.0
    # no pose: the emulator's rest pose; a scenario's start pose is beside its path, in the
    # path file (`start:`, which crane sim applies)
