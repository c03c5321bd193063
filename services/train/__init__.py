"""train service."""
