"""The rcssserver game backend: server, teams and a corner-kick trainer for one game."""
