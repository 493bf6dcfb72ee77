"""``corridor export``: the console's four exports, or its archive, from a database file."""

from __future__ import annotations

import zipfile

import pytest

import corridor
from tests.server.conftest import ADMIN, ONE_ROUND, Player, create_study, protocol_content


@pytest.fixture
def finished(client, clock, tmp_path, db_url):
    """(database URL, study code, HTTP client) with one finished participant and one who
    only consented."""
    code = create_study(client, protocol_content(tmp_path / "protocol", **ONE_ROUND))
    Player(client, code).finish(clock)
    Player(client, code)
    return db_url, code, client


def test_the_exports_are_the_consoles(finished, tmp_path, capsys):
    url, code, client = finished
    out = tmp_path / "exports"
    assert corridor.main(["export", "--db", url, "--study", code, "--out", str(out)]) == 0
    assert "turns.csv (5 rows)" in capsys.readouterr().out
    for kind in ("rounds", "turns", "surveys"):
        served = client.get(f"/api/admin/studies/{code}/export/{kind}.csv", headers=ADMIN)
        assert (out / f"{kind}.csv").read_text() == served.text, kind
    people = (out / "participants.csv").read_text().splitlines()
    assert len(people) == 3  # the header, the finished one, the one who only consented


def test_the_archive_holds_the_analysis_inputs(finished, tmp_path, capsys):
    url, code, _ = finished
    archive = tmp_path / "study.zip"
    assert corridor.main(["export", "--db", url, "--study", code, "--archive", str(archive)]) == 0
    names = zipfile.ZipFile(archive).namelist()
    for name in ("rounds.csv", "turns.csv", "analysis/rounds.csv", "README.md", "SHA256SUMS"):
        assert f"corridor-{code}/{name}" in names


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--study", "nosuch", "--out", "x"], "has no study 'nosuch'"),
        (["--study", "{code}", "--archive", "x.zip", "--include-simulated"],
         "--include-simulated goes with --out"),
        (["--study", "{code}"], "one of the arguments --out --archive is required"),
    ],
)  # fmt: skip
def test_bad_input_is_a_one_line_error(finished, tmp_path, capsys, args, message):
    url, code, _ = finished
    args = [a.format(code=code) for a in args]
    with pytest.raises(SystemExit) as stop:
        corridor.main(["export", "--db", url, *args])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_a_missing_database_file_is_named(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        corridor.main(["export", "--db", f"sqlite:///{tmp_path}/none.sqlite", "--study", "x",
                       "--out", str(tmp_path)])  # fmt: skip
    assert stop.value.code == 2 and "no database file" in capsys.readouterr().err
