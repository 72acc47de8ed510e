"""The worker: plays corner-kick-only games and publishes their results."""
