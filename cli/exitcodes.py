"""Named exit codes of the `cornerfarm` command."""

OK = 0
FAILURE = 1
"""An unexpected failure; the message says what happened."""
USAGE = 2
"""Bad command line (argparse uses 2 too)."""
CONFIG = 3
"""The campaign or settings file has problems; each is listed."""
CONNECT = 4
"""The bus could not be opened or the coordinator could not be reached."""
NOT_FOUND = 5
"""What was asked for does not exist (an opponent the Selector cannot place, an empty table)."""
STORE = 6
"""The campaign database cannot be used with this campaign: another campaign's, or its
campaign changed (each change named), or written by a newer cornerfarm, or no database."""
REFUSED = 7
"""A worker the coordinator takes no more games from: its programs, formation files or
server differ from what the campaign pins, or it was excluded (`exclude-worker`)."""
INTERRUPTED = 130
"""Stopped by Ctrl-C."""
