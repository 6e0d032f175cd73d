"""hardware package (filled by its issue)."""
