"""Application commands on top of the service: the `crane` CLI, the operator client,
sim, hil, demo, plot, doctor."""
