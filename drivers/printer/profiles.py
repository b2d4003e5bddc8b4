"""Old home of the printer profiles; they are core data now, in :mod:`pmt_lab.printers`.

Kept as a re-export so that imports written before the move keep working; new code imports
:mod:`pmt_lab.printers`.
"""

from pmt_lab.printers import (
    DEFAULT_PROFILE,
    GENERIC_LIMITS,
    PAPER_PITCH,
    PROFILES,
    ExposureLimits,
    PrinterProfile,
    get_profile,
    pitch_note,
)

__all__ = [
    "DEFAULT_PROFILE",
    "GENERIC_LIMITS",
    "PAPER_PITCH",
    "PROFILES",
    "ExposureLimits",
    "PrinterProfile",
    "get_profile",
    "pitch_note",
]
