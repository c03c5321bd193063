"""infer service."""
