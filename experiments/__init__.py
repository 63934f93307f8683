"""Package data dsrl_drake.resources.experiments (see dsrl_drake/resources)."""
