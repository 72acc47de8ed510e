"""Example campaigns shipped with cornerfarm (loaded with importlib.resources)."""
