"""``corridor robot``'s mistakes are one line and exit status 2, never a traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

import corridor
from bots.local import free_port
from study_protocol import DEFAULT_PROTOCOL

ROBOT_JSON = Path(DEFAULT_PROTOCOL).parent / "robot.json"


def _fails(capsys, *args) -> str:
    with pytest.raises(SystemExit) as exit_:
        corridor.main(["robot", *args])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1, err
    return err


def test_simulate_refuses_bad_sizes_and_an_unreachable_server(capsys):
    url = f"http://127.0.0.1:{free_port()}"
    base = ["simulate", "--url", url, "--admin-token", "x"]
    assert "--participants must be at least 1" in _fails(capsys, *base, "--participants", "0")
    assert "--trials must be at least 1" in _fails(capsys, *base, "--trials", "0")
    assert "--dropouts must be within" in _fails(capsys, *base, "--dropouts", "1.5")
    assert "cannot reach" in _fails(capsys, *base, "--participants", "1", "--trials", "1")


def test_bag_refuses_a_missing_bag_and_a_web_protocol(capsys, tmp_path):
    out = str(tmp_path / "out")
    missing = str(tmp_path / "none.bag")
    assert "no bag at" in _fails(
        capsys, "bag", missing, "--protocol", str(ROBOT_JSON), "--out", out
    )
    err = _fails(capsys, "bag", missing, "--protocol", str(DEFAULT_PROTOCOL), "--out", out)
    assert "web study's protocol" in err
