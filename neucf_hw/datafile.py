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
        raise error(f"{what} {path} is not valid {'json' if is_json else 'yaml'}: {exc}") from None


def update_data_file(path: str | Path, updates: dict[str, Any], what: str,
                     error: type[Exception] = ValueError) -> None:
    """Set the top-level keys ``updates`` in the YAML / JSON mapping file ``path``, keeping its other
    keys (in their order) and, for YAML, the comment lines at its top. The new text goes to a temporary
    file beside it that then replaces it (os.replace), so the file is whole at every instant, old or new."""
    import os
    import stat
    import tempfile

    path = Path(path)
    data = read_data_file(path, what, error)
    if not isinstance(data, dict):
        raise error(f"{what} {path} does not hold a mapping at the top level")
    data.update(updates)
    if path.suffix.lower() == ".json":
        text = json.dumps(data, indent=2) + "\n"
    else:
        import yaml

        head = "".join(line for line in _leading_comments(path.read_text()))
        text = head + yaml.safe_dump(data, sort_keys=False, default_flow_style=None)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, stat.S_IMODE(path.stat().st_mode))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _leading_comments(text: str) -> list[str]:
    out = []
    for line in text.splitlines(keepends=True):
        if not line.startswith("#"):
            break
        out.append(line if line.endswith("\n") else line + "\n")
    return out
