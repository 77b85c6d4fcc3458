"""The package version: a leaf module that ``handpin/__init__.py`` and the build (pyproject) read."""

__version__ = "0.1.0"
