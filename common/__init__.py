"""Shared by the coordinator and the workers: statistics, wire messages, errors."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("cornerfarm")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+source"
