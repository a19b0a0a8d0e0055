# The crane: real valves and sensors on can0, SCHED_FIFO where permitted.
controller: ../controllers/path_p_ff.yaml
crane_id: hmf1
clock: realtime
rt: {enabled: true, priority: 80, lock_memory: true, cpus: [1]}
hal:
  backend: can
  can:
    interface: socketcan
    channel: can0
