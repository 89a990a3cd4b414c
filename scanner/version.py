"""The package version, in a module of its own so anything can import it at any time."""

__version__ = "0.1.0"
