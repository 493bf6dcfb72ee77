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
