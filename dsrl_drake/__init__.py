"""dsrl_drake: time-invariant dynamical-system policies with learned stiffness, in Drake."""

__version__ = "0.1.0"
