"""Package data dsrl_drake.resources.models (see dsrl_drake/resources)."""
