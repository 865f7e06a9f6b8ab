"""Recordings: the :class:`Recording` container, its file formats, and import from lab recordings.

Modules, one idea each:

* :mod:`~jaxskill.io.recording`: ``Recording``, ``validate``, ``UNITS``;
* :mod:`~jaxskill.io.atomic`: ``atomic_write``;
* :mod:`~jaxskill.io.outputs`: ``check_output``, ``staged_dir``, ``staged_files``: where a command may write,
  and multi-file outputs renamed into place as one unit;
* :mod:`~jaxskill.io.npz`, :mod:`~jaxskill.io.csv_native`: the native ``.npz`` and CSV formats;
* :mod:`~jaxskill.io.options`: ``ImportOptions``, the options every importer shares;
* :mod:`~jaxskill.io.ros`, :mod:`~jaxskill.io.c3d`, :mod:`~jaxskill.io.csv_import`: ``from_rosbag``
  (ROS 1 / ROS 2 bags), ``from_c3d``, ``from_csv`` (CSV exports through a column map);
* :mod:`~jaxskill.io.clock`: their shared back end, several device streams onto one clock;
* :mod:`~jaxskill.io.import_report`: ``ImportReport``, ``StreamInfo``;
* :mod:`~jaxskill.io.events`: ``read_events``, ``with_events`` (perturbation events);
* :mod:`~jaxskill.io.export`: ``to_rosbag``, ``DEVICE_RATES``, ``DEFAULT_TOPICS``;
* :mod:`~jaxskill.io.loader`: ``load`` and ``load_with_report``: any source, the reader picked by its format;
* :mod:`~jaxskill.io.trajectory`: ``load_trajectory`` (channels over time, e.g. for a DMP).

``load(path, ImportOptions(...))`` reads a jaxskill ``.npz``/``.csv``, a ROS 1/2 bag, a C3D file or a CSV
export alike.
"""

from .atomic import atomic_write as atomic_write
from .c3d import from_c3d as from_c3d
from .csv_import import from_csv as from_csv
from .csv_native import load_csv as load_csv
from .csv_native import save_csv as save_csv
from .events import read_events as read_events
from .events import with_events as with_events
from .export import DEFAULT_TOPICS as DEFAULT_TOPICS
from .export import DEVICE_RATES as DEVICE_RATES
from .export import to_rosbag as to_rosbag
from .import_report import ImportReport as ImportReport
from .import_report import StreamInfo as StreamInfo
from .loader import load as load
from .loader import load_with_report as load_with_report
from .loader import source_format as source_format
from .npz import load_npz as load_npz
from .npz import save_npz as save_npz
from .options import ImportOptions as ImportOptions
from .outputs import OutputExistsError as OutputExistsError
from .outputs import check_output as check_output
from .outputs import staged_dir as staged_dir
from .outputs import staged_files as staged_files
from .recording import UNITS as UNITS
from .recording import Recording as Recording
from .recording import validate as validate
from .ros import bag_topics as bag_topics
from .ros import default_topics as default_topics
from .ros import from_rosbag as from_rosbag
from .trajectory import Trajectory as Trajectory
from .trajectory import load_trajectory as load_trajectory

__all__ = [
    "Recording", "validate", "UNITS", "atomic_write", "check_output", "staged_dir", "staged_files",
    "OutputExistsError",
    "save_npz", "load_npz", "save_csv", "load_csv", "load", "load_with_report", "source_format",
    "load_trajectory", "Trajectory",
    "ImportOptions", "ImportReport", "StreamInfo",
    "from_rosbag", "bag_topics", "default_topics", "from_c3d", "from_csv", "read_events", "with_events",
    "to_rosbag", "DEVICE_RATES", "DEFAULT_TOPICS",
]
