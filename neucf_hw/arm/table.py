"""The table frame W (cm) and the arm's base frame (m), as the driver reads them from a
calibration file's ``table_to_base`` block. The type itself lives in ``neucf_hw.geometry``."""
from __future__ import annotations

from pathlib import Path

from ..datafile import read_data_file
from ..geometry import START_CM, TABLE_SIZE_CM, TableFrame, TableFrameError

__all__ = ["START_CM", "TABLE_SIZE_CM", "TableFrame", "TableFrameError", "load_table_frame"]


def load_table_frame(path: str | Path) -> TableFrame:
    """Read the ``table_to_base`` block of a calibration file (YAML or JSON)."""
    data = read_data_file(path, "calibration file", TableFrameError)
    if not isinstance(data, dict) or "table_to_base" not in data:
        raise TableFrameError(f"calibration file {path} has no 'table_to_base' block (W cm -> base m)")
    return TableFrame.from_mapping(data["table_to_base"], where=f"{path}: table_to_base")
