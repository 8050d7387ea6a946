"""The output folder's public names, now defined in :mod:`psk_verify.io.outfolder`.

Kept so that ``psk_verify.report.outfolder.MARKER`` (read by the pytest plugin until
its split, issue 12) and the names ``psk_verify.report`` re-exports keep working.
"""
from __future__ import annotations

from ..io.outfolder import (
    ALL_FORMATS,
    MARKER,
    OUTPUT_FILES,
    check_out_dir,
    check_out_file,
    input_files,
    output_error,
    output_names,
    write_folder,
    written_outputs,
)

__all__ = ['ALL_FORMATS', 'MARKER', 'OUTPUT_FILES', 'check_out_dir', 'check_out_file', 'input_files', 'output_error',
           'output_names', 'write_folder', 'written_outputs']
