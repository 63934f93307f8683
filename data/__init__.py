"""Shipped with dsrl_drake as the package data dsrl_drake.resources.data (see dsrl_drake/resources)."""
