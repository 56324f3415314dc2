"""`neucf --log-level L emulator ...`: the level before the sub-command, as the README says."""
from __future__ import annotations

import pytest

from neucf_hw.cli.main import main as neucf


def test_log_level_before_the_emulator_sub_command_reaches_the_emulator(capsys) -> None:
    # a port the emulator refuses: it read the options (neucf's parser refused --port before)
    assert neucf(["--log-level", "DEBUG", "emulator", "--port", "70000", "--no-scene"]) == 2
    err = capsys.readouterr().err
    assert err == "kortex-emulator: command line: port 70000 must be a whole number in [0, 65535] (0: any free one)\n"
    with pytest.raises(SystemExit) as stop:  # the level is passed on: the emulator checks it
        neucf(["--log-level=LOUD", "emulator", "--no-scene"])
    assert stop.value.code == 2 and "argument --log-level: invalid choice: 'LOUD'" in capsys.readouterr().err
