# SIL of Paper D's EHA crane over Zenoh: `crane emulator --plant eha` in another process, then
# `crane run --config config/run/sil_zenoh_eha.yaml --path config/paths/reproduce_c1.yaml`
# (or `crane hil --plant eha --config ...`). As sil_zenoh.yaml, with the EHA controller and the
# main and knuckle cylinders on servo drives: each command carries their control words, each
# sensor message their reports (contracts/emulator.py DriveCommand, DriveStatus).
controller: ../controllers/eha_anti_swing_2d.yaml
crane_id: hmf1
clock: realtime
zenoh:
  listen: ["tcp/127.0.0.1:7450"]     # operators (crane path/status/...) connect here
hal:
  backend: zenoh
  zenoh:
    connect: ["tcp/127.0.0.1:7447"]  # the emulator node listens here
    lockstep: false
    stale_periods: 50  # as sil_zenoh.yaml: this shared VM stalls processes for up to 250 ms
    drives: [main, knuckle]
    dc_link_max_v: 800  # the drives' own overvoltage trip (plant eha: eha.drive.overvoltage)
scheduler: {overrun_policy: catch_up, max_consecutive_overruns: 100}
