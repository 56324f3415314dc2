"""Reading the YAML / JSON files people edit by hand (calibrations, configs), with errors that name the file."""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any


def write_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename: a reader
    sees the old file or the new one, never half of one."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", newline="") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_data_file(path: str | Path, what: str, error: type[Exception] = ValueError) -> Any:
    """Parse ``path`` as JSON when it ends in .json, as YAML otherwise; failures raise ``error``
    with a sentence naming ``what`` (e.g. "calibration file") and the path."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    is_json = path.suffix.lower() == ".json"
    try:
        if is_json:
            return json.loads(text)
        import yaml

        return yaml.safe_load(text)
    except Exception as exc:  # json.JSONDecodeError, yaml.YAMLError
        raise error(f"{what} {path} is not valid {'json' if is_json else 'yaml'}: {_one_line(exc)}") from None


def _one_line(exc: Exception) -> str:
    """A parser's complaint as one line: the problem and where (YAML's own text spans lines)."""
    problem, mark = getattr(exc, "problem", None), getattr(exc, "problem_mark", None)
    if problem and mark is not None:
        return f"{problem} at line {mark.line + 1}, column {mark.column + 1}"
    return " ".join(str(exc).split())
