"""Recordings: the :class:`Recording` container, its file formats, and import from lab recordings.

Modules: :mod:`~jaxskill.io.recording` (``Recording``, ``validate``, ``UNITS``),
:mod:`~jaxskill.io.atomic` (``atomic_write``), :mod:`~jaxskill.io.npz` and :mod:`~jaxskill.io.csv_native`
(the native formats), :mod:`~jaxskill.io.loader` (``load`` by format).
"""

from .atomic import atomic_write as atomic_write
from .csv_native import load_csv as load_csv
from .csv_native import save_csv as save_csv
from .loader import load as load
from .npz import load_npz as load_npz
from .npz import save_npz as save_npz
from .recording import UNITS as UNITS
from .recording import Recording as Recording
from .recording import validate as validate

__all__ = ["Recording", "validate", "save_npz", "load_npz", "save_csv", "load_csv", "load",
           "atomic_write", "UNITS"]
