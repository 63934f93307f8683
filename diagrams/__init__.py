"""Package data dsrl_drake.resources.diagrams (see dsrl_drake/resources)."""
