"""estimators package (filled by its issue)."""
