"""The runtime service: the run config, the command server, and their composition with
the core and a HAL backend (`crane run`)."""
