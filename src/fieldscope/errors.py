"""User-facing errors.

Every problem a user can fix (a missing file, an unknown field, a bad option) is raised as a
:class:`FieldscopeError` subclass whose message is one line that names the problem. The CLI prints that
line and exits with status 2; the Python API lets it propagate.
"""

from __future__ import annotations


class FieldscopeError(Exception):
    """Base class of every error fieldscope reports to a user."""


class DataError(FieldscopeError):
    """A file cannot be read: missing, truncated, corrupt, or of an unknown format."""


class FieldNotFoundError(FieldscopeError):
    """A requested field (dataset) does not exist in the data."""


class InvalidParameterError(FieldscopeError):
    """An option has a value that cannot work (unknown colormap, bad size, bad range...)."""


class ResourceError(FieldscopeError):
    """A request would not fit in host or device memory."""


class DeviceError(FieldscopeError):
    """A requested compute device does not exist or cannot be initialised."""
