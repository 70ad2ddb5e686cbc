"""Part labels of the simulated scene (one ``uint8`` per triangle, carried by every hit)."""

from __future__ import annotations

import enum


class Part(enum.IntEnum):
    """What a triangle of the scene belongs to.

    The values are stable: they are written to files (PLY ``part`` property) and carried by the
    Rust kernels as ``u8``.
    """

    REFLECTIVE = 0  #: the reflective (front, concave, focus-side) face of the shell
    REAR = 1  #: the rear face of the shell, film + metal behind the reflective face; what is scanned
    RIB = 2  #: the transversal parabolic ribs behind the shell
    FLOOR = 3  #: the room floor
    WALL = 4  #: the room walls and ceiling

    @classmethod
    def shell(cls) -> tuple[Part, ...]:
        """Parts that belong to the collector shell."""
        return (cls.REFLECTIVE, cls.REAR)

    @classmethod
    def structure(cls) -> tuple[Part, ...]:
        """Parts that move with the collector under load (shell and ribs)."""
        return (cls.REFLECTIVE, cls.REAR, cls.RIB)
