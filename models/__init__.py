"""Shipped with dsrl_drake as the package data dsrl_drake.resources.models (see dsrl_drake/resources)."""
