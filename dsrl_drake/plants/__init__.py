"""plants layer."""
