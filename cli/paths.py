"""Paths a command writes: refused early, and never replaced by surprise."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from cornerfarm.common.errors import InvalidInputError

IMAGE_SUFFIXES = (".png", ".svg", ".pdf", ".jpg")


def plot_directory(path: Path, option: str) -> Path:
    """`path` as a directory for plots: refused, before any work, when it is a file or
    looks like one (a plot command writes several images into it)."""
    if path.exists() and not path.is_dir():
        raise InvalidInputError(f"{option} {path} is a file; give a directory for the plots")
    if not path.exists() and path.suffix.lower() in IMAGE_SUFFIXES:
        raise InvalidInputError(
            f"{option} {path} looks like an image file; give a directory: one image per "
            "plot is written into it"
        )
    return path


def replaceable(path: Path, ours: Callable[[Path], bool], force: bool, option: str) -> Path:
    """`path`, if writing it replaces nothing, or only a file this command wrote (`ours`),
    or `force` says so; else InvalidInputError naming the file and --force."""
    if path.exists() and not force and not ours(path):
        raise InvalidInputError(
            f"{path} exists and was not written by this command; choose another {option} "
            "or add --force to replace it"
        )
    return path
