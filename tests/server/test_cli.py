"""``corridor serve`` reports a user's mistake in one line, with exit status 2."""

from __future__ import annotations

import pytest

import corridor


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
