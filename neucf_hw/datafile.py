"""Reading the YAML / JSON files people edit by hand (calibrations, configs), with errors that name the file."""
from __future__ import annotations

import errno
import json
import os
import stat
import tempfile
from pathlib import Path
from typing import Any


def write_atomic(path: str | Path, text: str | bytes) -> None:
    """Write ``text`` (or bytes: an encoded image) to ``path`` through a temporary file in the same folder and a rename: a reader
    sees the old file or the new one, never half of one. A replaced file keeps its permissions, a
    new one gets what the umask gives (as ``open`` would; not the temporary file's 0600), and a
    symbolic link stays one: its target is replaced."""
    path = Path(path)
    if path.is_symlink():
        path = path.resolve()
    if path.is_dir():  # said of the user's path, not of the temporary file renamed onto it
        raise IsADirectoryError(errno.EISDIR, "is a directory", str(path))
    mode = stat.S_IMODE(path.stat().st_mode) if path.exists() else 0o666 & ~_umask()
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with (os.fdopen(fd, "wb") if isinstance(text, bytes) else os.fdopen(fd, "w", newline="")) as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _umask() -> int:
    """The process's umask, read without changing it where Linux says it (os.umask sets it too,
    which another thread creating a file at that moment would see)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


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


def update_data_file(path: str | Path, updates: dict[str, Any], what: str,
                     error: type[Exception] = ValueError) -> None:
    """Set the top-level keys ``updates`` in the YAML / JSON mapping file ``path``, keeping its other
    keys (in their order) and, for YAML, the comment lines at its top. The new text goes to a temporary
    file beside it that then replaces it (os.replace), so the file is whole at every instant, old or new."""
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
    write_atomic(path, text)


def _leading_comments(text: str) -> list[str]:
    out = []
    for line in text.splitlines(keepends=True):
        if not line.startswith("#"):
            break
        out.append(line if line.endswith("\n") else line + "\n")
    return out
