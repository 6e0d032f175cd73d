"""scenarios package (filled by its issue)."""
