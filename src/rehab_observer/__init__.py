"""High-gain velocity observer (40)-(41) and its node."""
