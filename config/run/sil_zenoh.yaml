# SIL: the runtime here, the emulator node (`crane emulator`) in another process, over Zenoh.
controller: ../controllers/path_p_ff.yaml
crane_id: hmf1
clock: realtime
hal:
  backend: zenoh
  zenoh:
    connect: ["tcp/127.0.0.1:7447"]
    lockstep: false
