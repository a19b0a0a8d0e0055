# SIL: the runtime here, the emulator node (`crane emulator`) in another process, over Zenoh.
controller: ../controllers/path_p_ff.yaml
crane_id: hmf1
clock: realtime
zenoh:
  listen: ["tcp/127.0.0.1:7450"]     # operators (crane path/status/...) connect here
hal:
  backend: zenoh
  zenoh:
    connect: ["tcp/127.0.0.1:7447"]  # the emulator node listens here
    lockstep: false
    # A shared virtual machine stalls processes for 20-140 ms at times (see README); 3 periods
    # (30 ms) would trip on that. A deployment on an RT kernel keeps the default of 3.
    stale_periods: 25
# after a stall the emulated crane has moved on: run the missed periods (see hil_udp.yaml)
scheduler: {overrun_policy: catch_up, max_consecutive_overruns: 20}
