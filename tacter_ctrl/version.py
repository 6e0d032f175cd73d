"""The product's version (lowest layer: the CLI and the package both read it)."""

__version__ = "0.1.0"
