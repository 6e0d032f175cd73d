"""planners package (filled by its issue)."""
