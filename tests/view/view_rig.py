"""A ``neucf`` process with the live view, for the browser tests: started on free ports, its
printed addresses read from stderr, stopped with SIGINT (Ctrl-C) at the end."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Optional

REPO = Path(__file__).resolve().parents[2]
CHROMIUM = Path(os.environ.get("NEUCF_CHROMIUM", "/usr/bin/chromium"))  # Debian's, or another build
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
ARTEFACTS = Path(os.environ.get("NEUCF_ARTEFACTS", REPO / "tmp" / "artefacts"))


def browser_skip_reason() -> Optional[str]:
    """Why the browser tests cannot run here, or None."""
    if not CHROMIUM.exists():
        return f"Chromium is not installed at {CHROMIUM} (apt-get install chromium; .ci/run installs it)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed (pip install -e '.[test]')"
    return None


def launch_chromium(playwright):
    return playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)


class NeucfProcess:
    def __init__(self, argv: list[str], cwd: Path, env: Optional[dict[str, str]] = None) -> None:
        """``env``: the environment to start it in (default: this process's, with the repo on PYTHONPATH)."""
        if env is None:
            env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
        self.proc = subprocess.Popen([sys.executable, "-m", "neucf_hw.cli.main", *argv], cwd=cwd, env=env,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.stderr: list[str] = []
        self.stdout: list[str] = []
        self._pumps = [threading.Thread(target=self._pump, args=(stream, sink), daemon=True)
                       for stream, sink in ((self.proc.stderr, self.stderr), (self.proc.stdout, self.stdout))]
        for pump in self._pumps:
            pump.start()

    @staticmethod
    def _pump(stream, sink: list[str]) -> None:
        for line in stream:
            sink.append(line.rstrip("\n"))

    def wait_for(self, pattern: str, timeout_s: float = 60.0) -> re.Match:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in list(self.stderr):
                m = re.search(pattern, line)
                if m:
                    return m
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"no line matching {pattern!r}; stderr so far:\n" + "\n".join(self.stderr))

    def interrupt(self, timeout_s: float = 30.0) -> Optional[int]:
        """Ctrl-C: SIGINT, then the exit code (None, and the process killed, if it did not end)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            code = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.close()
            return None
        for pump in self._pumps:  # what it printed last is in stdout / stderr too
            pump.join(timeout=10)
        return code

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=5)
