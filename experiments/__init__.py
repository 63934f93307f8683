"""Shipped with dsrl_drake as the package data dsrl_drake.resources.experiments (see dsrl_drake/resources)."""
