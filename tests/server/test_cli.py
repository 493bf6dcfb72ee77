"""``corridor serve`` reports a user's mistake in one line, with exit status 2, and shows only
the admin token it made itself."""

from __future__ import annotations

import os
import socket
import subprocess
import sys

import pytest

import corridor
from tests.conftest import write_protocol


def test_a_missing_protocol_file_is_named(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        corridor.main(["serve", "--protocol", str(tmp_path / "nope.json"), "--db", "sqlite://"])
    assert stop.value.code == 2
    assert "nope.json does not exist" in capsys.readouterr().err


def test_serve_is_registered():
    parser = corridor.build_parser()
    args = parser.parse_args(["serve", "--port", "9001", "--host", "0.0.0.0"])
    assert (args.port, args.host, args.db, args.protocol) == (9001, "0.0.0.0", None, None)


@pytest.mark.parametrize(
    ("url", "message"),
    [
        ("nonsense", "not a database URL"),
        ("postgresql://postgres@127.0.0.1:notaport/x", "not a database URL"),
        ("postgresql://postgres:secret@127.0.0.1:notaport/x", "postgres:***@"),
        ("postgresql://postgres:secret@127.0.0.1:1/x", "Connection refused"),
        ("sqlite:////no/such/folder/study.sqlite", "unable to open database file"),
    ],
)
def test_a_database_that_cannot_be_opened_is_named_in_one_line(url, message, capsys):
    with pytest.raises(SystemExit) as stop:
        corridor.main(["serve", "--db", url, "--port", "1"])
    err = capsys.readouterr().err
    assert stop.value.code == 2, err
    assert message in err and err.count("\n") == 1 and "secret" not in err, err


def test_serve_prints_the_admin_token_only_when_it_made_it(tmp_path):
    """A token from the environment is masked in the experimenter link; a generated one is
    printed, as the only way to learn it. Two real ``corridor serve`` processes, on a port that
    is taken, so that each stops right after printing."""
    protocol = write_protocol(tmp_path, "cli")
    own = "own-secret-token-5f2a"
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        runs = {}
        for token in (own, None):
            env = {k: v for k, v in os.environ.items() if k != "CORRIDOR_ADMIN_TOKEN"}
            env |= {"CORRIDOR_ADMIN_TOKEN": token} if token else {}
            args = ["serve", "--port", str(taken.getsockname()[1]), "--protocol", str(protocol),
                    "--db", f"sqlite:///{tmp_path / f'{bool(token)}.sqlite'}"]  # fmt: skip
            runs[token] = subprocess.Popen(
                [sys.executable, "-c", "import corridor, sys; sys.exit(corridor.main())", *args],
                env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            )  # fmt: skip
        printed = {token: run.communicate(timeout=120)[0] for token, run in runs.items()}
    (masked,) = [line for line in printed[own].splitlines() if line.startswith("Experimenter:")]
    assert masked.endswith("/admin.html#token=*** (the token in CORRIDOR_ADMIN_TOKEN)")
    assert own not in printed[own]
    (shown,) = [line for line in printed[None].splitlines() if line.startswith("Experimenter:")]
    generated = shown.rsplit("#token=", 1)[1]
    assert len(generated) >= 24 and "*" not in generated
