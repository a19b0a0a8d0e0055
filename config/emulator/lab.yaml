# The "lab" plant: the nominal plant with the non-idealities of the seed's laboratory crane
# switched on (TARGETS.md "Plants"). Only what differs from the nominal plant is written here;
# everything else comes from the base file.
base: nominal.yaml

cylinders:
  # Paper A Table 5: the deadbands identified on the laboratory crane, per direction
  slew: {deadband_out: 0.23, deadband_in: -0.26}
  main: {deadband_out: 0.24, deadband_in: -0.22}
  knuckle: {deadband_out: 0.21, deadband_in: -0.31}
