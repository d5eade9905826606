"""Physics of the simulated rig: the damper on the dyno, with the effects real rigs show."""
