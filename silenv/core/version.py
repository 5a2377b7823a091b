"""The version of silenv (one place; ``silenv.__version__`` and the package metadata read it)."""

__version__ = "0.1.0"
