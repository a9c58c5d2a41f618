"""How cars and wheelsets are numbered: from 1 wherever a user sees one, from 0 inside arrays.

Inside the engine a car or a wheelset is a 0-based array position: car 0 leads and wheelsets
0-3 run front to rear of their car (:class:`~vrbi_ros.engine.vehicle.Train`,
``wheelset_dof(0)``, :class:`~vrbi_ros.engine.safety.SafetySummary`, every array of shape
(..., cars, 4, ...), the flat per-wheelset arrays of the messages and of
``max_yq_per_wheelset`` at position ``(car - 1) * 4 + (wheelset - 1)``).

Everywhere a user sees a car or a wheelset *number* - the summaries and their ``--json``
(``worst``, a criterion's ``peak_at`` and ``first_exceedance``), ``vrbi monitor``'s dashboard and
``--json-lines``, the NetCDF coordinates ``car`` and ``wheelset``, the ``car`` / ``wheelset``
fields of DerailmentStatus and CriterionStatus, Rerun entity paths and logs, diagnostics, figures -
it is numbered from 1, as the field counts: car 1 leads, wheelsets 1-4 front to rear.  A message
field that names no place yet holds :data:`NO_PLACE` (0).

These functions are the one place where one is turned into the other.
"""

from __future__ import annotations

__all__ = ["FIRST", "NO_PLACE", "number", "index", "place", "flat_place"]

#: the number of the leading car and of a car's front wheelset
FIRST = 1
#: what a message's car / wheelset field holds while there is no place to name (no sample yet)
NO_PLACE = 0


def number(i: int | None) -> int | None:
    """The number (from 1) a user sees for the 0-based car or wheelset index ``i``; None stays None."""
    if i is None:
        return None
    i = int(i)
    if i < 0:
        raise ValueError(f"a car or wheelset index is >= 0, got {i}")
    return i + FIRST


def index(n: int) -> int:
    """The 0-based array index of car or wheelset number ``n`` (from 1)."""
    n = int(n)
    if n < FIRST:
        raise ValueError(f"cars and wheelsets are numbered from {FIRST}, got {n}")
    return n - FIRST


def place(car: int | None, wheelset: int | None) -> dict:
    """{"car", "wheelset"}: the numbers of the 0-based indices ``car``, ``wheelset`` (None stays None)."""
    return {"car": number(car), "wheelset": number(wheelset)}


def flat_place(i: int, wheelsets_per_car: int) -> tuple[int, int]:
    """(car, wheelset) numbers of position ``i`` of a flat per-wheelset array (car-major)."""
    car, wheelset = divmod(int(i), int(wheelsets_per_car))
    return number(car), number(wheelset)
