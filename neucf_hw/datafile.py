"""Reading the YAML / JSON files people edit by hand (calibrations, configs), with errors that name the file."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any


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
