"""Package data dsrl_drake.resources.data (see dsrl_drake/resources)."""
