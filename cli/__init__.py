"""The `cornerfarm` command: a thin shell over the importable functions."""
