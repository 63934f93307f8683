"""Shipped with dsrl_drake as the package data dsrl_drake.resources.diagrams (see dsrl_drake/resources)."""
