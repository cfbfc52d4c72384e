"""The package version (JAX-free; every module that records it imports it from here)."""
__version__ = "0.2.1"
