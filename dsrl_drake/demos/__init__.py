"""demos layer."""
