"""The package version (one place; the H5MD writer records it as the file's creator)."""
__version__ = "0.1.0"
