"""granmech files: one HDF5 layout for targets and impact runs, and LAMMPS dumps.

The layout is documented in docs/file-format.md.  Every file is written
atomically (:mod:`~granmech.io.atomic`), carries ``format_version`` and is
checked on reading (:func:`open_run`): an unknown version is refused with a
message that names it.

==========================  ================================================
:mod:`.atomic`              temporary file + fsync + rename
:mod:`.values`              dictionaries <-> HDF5 attributes, exactly
:mod:`.layout`              header, version check, /material, /box, /frames
:mod:`.targets`             target files (:func:`save_target`, :func:`load_target`)
:mod:`.runs`                impact run files (:func:`write_run`, :func:`read_run`, :func:`load_run`)
:mod:`.info`                what a file holds (`granmech info`)
:mod:`.lammps`              LAMMPS text dumps for OVITO / ParaView
==========================  ================================================
"""

from .atomic import atomic_h5, atomic_output
from .info import file_info
from .lammps import (DUMP_COLUMNS, dump_z_bounds, export_lammps_dump, export_lammps_dump_frames,
                     export_run_to_lammps, read_lammps_dump)
from .layout import (BOUNDARY, FORMAT, FORMAT_VERSION, FRAME_UNITS, KINDS, frame_names, frame_times,
                     iter_frames, n_frames, open_run, read_box, read_frame, read_material, write_box, write_frame,
                     write_header, write_material)
from .runs import LEDGER, SERIES, Checkpoint, RunRecord, load_run, read_config, read_run, run_state, write_run
from .targets import load_target, save_target
from .values import FormatError, read_dict_attrs, write_dict_attrs

__all__ = [
    "FORMAT", "FORMAT_VERSION", "FRAME_UNITS", "KINDS", "BOUNDARY", "FormatError",
    "atomic_output", "atomic_h5", "open_run", "write_header", "write_dict_attrs", "read_dict_attrs",
    "write_material", "read_material", "write_box", "read_box",
    "write_frame", "read_frame", "iter_frames", "n_frames", "frame_times", "frame_names",
    "save_target", "load_target", "file_info",
    "SERIES", "LEDGER", "Checkpoint", "RunRecord", "write_run", "read_run", "load_run", "read_config", "run_state",
    "DUMP_COLUMNS", "dump_z_bounds", "export_lammps_dump", "export_lammps_dump_frames", "export_run_to_lammps",
    "read_lammps_dump",
]
