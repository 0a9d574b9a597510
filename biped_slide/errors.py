"""Exceptions raised for bad input.

Every error that a user can cause (a missing file, a malformed URDF, a state
vector of the wrong length, an unwritable output directory) is raised as a
subclass of :class:`BipedSlideError` whose message names the bad value.  The
command line prints such a message on one line and exits with status 2.
"""

from __future__ import annotations


class BipedSlideError(ValueError):
    """Base class for errors caused by bad input to biped_slide."""


class ModelError(BipedSlideError):
    """The robot description cannot be used (missing, malformed, unsupported)."""


class StateError(BipedSlideError):
    """A state vector (q, v, ...) has the wrong shape or non-finite entries."""


class CodegenError(BipedSlideError):
    """Generated code cannot be written, built, or trusted."""


class OutputError(BipedSlideError):
    """An output directory or file cannot be created or written."""
