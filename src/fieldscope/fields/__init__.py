"""Fields: things that answer "what is the scalar value here?" on the device.

Each field kind lives in its own module with the same small interface (:class:`~.base.Field`).
"""

from .base import Field
from .grid import GridField

__all__ = ["Field", "GridField"]
