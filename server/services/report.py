"""A study's report and its archive, made in a child process (``server.offload``) from one
snapshot of the live data.

The report is what ``corridor analyze report`` makes of the study's analysed rows: the round
and survey exports of the participants who finished (or of everybody, on request). The archive
holds those very files (``analysis/``) beside every export, the protocol, the opponents'
manifest entries, the withdrawal log and a README naming the software and the exact command,
so the report can be made again elsewhere, the same to the last digit: the footer of both
names the inputs' sha256.

Both jobs write their answer to ``out``; the report's first line is its HTTP status (200, or
409 when the data cannot be read yet, with the reason; data the protocol's model cannot be fitted
to yet still get a report, its descriptive part). The analysis package (pandas,
matplotlib, SciPy: a second to import, and memory) is imported where it is used, so that the
server process never loads it; the fork server preloads it for the children.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import shlex
import zipfile
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import BinaryIO

from sqlalchemy import Connection, func, select
from sqlalchemy.orm import Session

from server.db import make_engine
from server.models import Participant, Study, Withdrawal
from server.services.export import exports_of, neutralise, status_column, write_csv

#: The analysis inputs as the archive names them (and the report's footer does).
ROUNDS, SURVEYS = "analysis/rounds.csv", "analysis/surveys.csv"
FUNNEL = "analysis/funnel.csv"
WITHDRAWAL_COLUMNS = ("participant_id", "withdrawn_at", "reason", "step", "rows_deleted")


def title(study: Study) -> str:
    return f"{study.name} (study {study.code})"


#: The report's GLMM of a study whose every block is human (the protocol leaving the paper's
#: model as it is): the pair's crossed random intercepts, as lme4 fits them (SPEC §7).
PAIRED_FORMULA = "success ~ condition + block_order + (1 | participant_id) + (1 | partner_id)"


def formula(study: Study) -> str:
    """The GLMM of the study's protocol (``analysis.formula``; a study stored before protocols
    had the section gets the paper's model); for a study of human blocks only, left at the
    paper's model, the crossed model :data:`PAIRED_FORMULA`."""
    from analysis.formula import DEFAULT_FORMULA

    data = json.loads(study.protocol_json)
    given = data.get("analysis", {}).get("formula", DEFAULT_FORMULA)
    if given == DEFAULT_FORMULA and set(data.get("blocks", {}).get("opponents", ())) == {"human"}:
        return PAIRED_FORMULA
    return given


def _people_only(rounds: bytes, study: Study) -> bytes:
    """For a model with ``partner_id``: the rounds that had a person across (a fallback
    agent's have no partner id, which the model would refuse)."""
    if "partner_id" not in formula(study):
        return rounds
    lines = rounds.decode().splitlines(keepends=True)
    header = next(csv.reader(lines[:1]))
    kind = header.index("partner_kind")
    kept = [line for line in lines[1:] if next(csv.reader([line]))[kind] == "human"]
    return "".join([lines[0], *kept]).encode()


def command(study: Study, surveys: bool) -> str:
    """The command that makes the report again from the archive (as `corridor analyze report`
    writes its own into the footer)."""
    words = ["corridor", "analyze", "report", "--rounds", ROUNDS]
    words += ["--surveys", SURVEYS] if surveys else []
    words += ["--funnel", FUNNEL]
    words += ["--out", "report", "--title", title(study), "--formula", formula(study)]
    return shlex.join([*words, "--nagq", "1"])


def chosen(
    connection: Connection, study: Study, include_unfinished: bool, include_simulated: bool = False
) -> set[str] | None:
    """The public ids of the participants a report is about: the finished ones, test data
    (``simulated``) left out unless asked for (None: all)."""
    if include_unfinished and include_simulated:
        return None
    whom = Participant.study_id == study.id
    if not include_unfinished:
        whom = whom & (Participant.stage == "complete")
    if not include_simulated:
        whom = whom & Participant.simulated.is_(False)
    return set(connection.scalars(select(Participant.public_id).where(whom)))


def analysis_inputs(
    connection: Connection,
    study: Study,
    now: datetime,
    include_unfinished: bool,
    include_simulated: bool = False,
) -> tuple[bytes, bytes | None]:
    """The rounds and surveys CSV the analysis reads: the exports' rows of the finished
    participants (all of them with ``include_unfinished``; test data only with
    ``include_simulated``); no surveys when none were answered."""
    keep = chosen(connection, study, include_unfinished, include_simulated)
    files = []
    for kind in ("rounds", "surveys"):
        out = io.BytesIO()
        rows = write_csv(connection, study, kind, now, out, participants=keep)
        files.append(out.getvalue() if rows or kind == "rounds" else None)
    return _people_only(files[0], study), files[1]


def funnel_csv(connection: Connection, study: Study, now: datetime) -> bytes:
    """The monitor's funnel of the study (real participants; the withdrawn where they stopped)
    as the report's and the archive's CSV."""
    from server.services.admin import monitor

    steps = monitor(Session(connection), study, now).funnel
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["step", "reached", "active", "abandoned", "withdrawn", "finished"])
    for f in steps:
        writer.writerow([f.step, f.reached, f.active, f.abandoned, f.withdrawn, f.finished])
    return out.getvalue().encode()


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def render(
    connection: Connection,
    study: Study,
    now: datetime,
    include_unfinished: bool,
    stylesheet_url: str | None = None,
    include_simulated: bool = False,
) -> str:
    """The report page of the study as of ``now``; raises ``analysis.data.DataError`` naming
    why the data cannot be analysed (yet)."""
    import pandas as pd

    from analysis.report import ReportMeta, render_report

    rounds, surveys = analysis_inputs(connection, study, now, include_unfinished, include_simulated)
    inputs = {ROUNDS: _sha256(rounds)}
    if surveys is not None:
        inputs[SURVEYS] = _sha256(surveys)
    funnel = funnel_csv(connection, study, now)
    inputs[FUNNEL] = _sha256(funnel)
    meta = ReportMeta(
        title=title(study),
        command=command(study, surveys is not None),
        inputs=inputs,
        generated_at=now.isoformat(timespec="seconds"),
        stylesheet_url=stylesheet_url,
        funnel=pd.read_csv(io.BytesIO(funnel)),
    )
    frames = [None if data is None else pd.read_csv(io.BytesIO(data)) for data in (rounds, surveys)]
    return render_report(*frames, meta, formula=formula(study)).html


def _snapshot(database_url: str, code: str, work: Callable[[Connection, Study], None]) -> None:
    """``work`` on one read-only transaction of the database: a consistent snapshot."""
    engine = make_engine(database_url, read_only=True)
    try:
        with engine.connect() as connection, connection.begin():
            study = Session(connection).scalars(select(Study).where(Study.code == code)).one()
            work(connection, study)
    finally:
        engine.dispose()


def write_report(
    out: BinaryIO,
    database_url: str,
    code: str,
    now: str,
    include_unfinished: bool,
    stylesheet_url: str,
    include_simulated: bool = False,
) -> None:
    """The child process's job: ``200`` and the report page, or ``409`` and why not."""
    from analysis.data import DataError

    def work(connection, study):
        try:
            page = render(
                connection,
                study,
                datetime.fromisoformat(now),
                include_unfinished,
                stylesheet_url,
                include_simulated,
            )
        except DataError as error:
            out.write(b"409\n" + f"no report yet: {error}".encode())
            return
        out.write(b"200\n" + page.encode())

    _snapshot(database_url, code, work)


class _Hashing:
    """A binary file that hashes what is written through it."""

    def __init__(self, file: BinaryIO):
        self.file, self.sha256 = file, hashlib.sha256()

    def write(self, data: bytes) -> int:
        self.sha256.update(data)
        return self.file.write(data)


def withdrawal_rows(connection: Connection, study: Study) -> list[tuple]:
    rows = connection.execute(
        select(
            Withdrawal.participant_public_id,
            Withdrawal.withdrawn_at,
            Withdrawal.reason,
            Withdrawal.step,
            Withdrawal.rows_deleted,
        )
        .where(Withdrawal.study_id == study.id)
        .order_by(Withdrawal.id)
    )
    return [
        (pid, when.isoformat(), neutralise(reason), step or "", json.dumps(deleted, sort_keys=True))
        for pid, when, reason, step, deleted in rows
    ]


def opponents_manifest(study: Study) -> dict:
    """The study's artefacts with their sha256 and, for shipped ones, their manifest entry."""
    from agents.opponent import MANIFEST

    shipped = {}
    if MANIFEST.exists():
        shipped = {e["sha256"]: e for e in json.loads(MANIFEST.read_text())["artefacts"]}
    return {
        kind: [
            {
                "sha256": a["sha256"],
                "file": Path(a["path"]).name,
                "manifest": shipped.get(a["sha256"]),
            }
            for a in artefacts
        ]
        for kind, artefacts in study.artefacts.items()
    }


def readme(
    study: Study,
    now: datetime,
    counts: dict[str, int],
    withdrawn: int,
    include_unfinished: bool,
    surveys: bool,
    identifiers: bool,
) -> str:
    from analysis.methods import software_versions
    from server.version import install_lines

    people = ", ".join(f"{counts.get(k, 0)} {k}" for k in ("finished", "active", "abandoned"))
    analysed = "every participant's" if include_unfinished else "the finished participants'"
    who = "every participant" if include_unfinished else "the finished participants only"
    versions = "\n".join(f"- {name} {version}" for name, version in software_versions().items())
    ids = (
        "- **Identifiers** (this archive was made with them, on request): the recruitment "
        "platform's ids (`prolific_pid`, `study_id`, `session_id`), every parameter of the "
        "participant's link (`url_params`) and the browser's user agent, in `participants.csv`. "
        "With them the rows name a person to whoever can look the ids up: share this archive "
        "only as the study's ethics approval allows.\n"
        if identifiers
        else "- No recruitment id, link parameter or user agent: participants appear only under "
        "the code the study gave them (`participant_id`, e.g. `p1a2b3c4d`), which the "
        "participant was shown so that they could ask for their data to be withdrawn.\n"
    )
    return f"""# {title(study)}: data archive

As of {now.isoformat(timespec="seconds")}; the study is {study.status}. Participants: {people}; \
{withdrawn} withdrawn (their data deleted; `withdrawals.csv` logs when and why). This archive \
holds {who}; simulated participants (test data) are left out.
Protocol sha256 {study.protocol_sha256}.

## Make the report again

With the software below installed, in this folder:

    {command(study, surveys)}

`analysis/rounds.csv`{" and `analysis/surveys.csv`" if surveys else ""} hold {analysed} rows of \
the exports, as the study server's report read them; SHA256SUMS lists every file's sha256 (the
report's footer names the inputs' too).

## Personal data in this archive

{ids}- Per participant (`participants.csv`): age and gender as given, the times of consent,
  completion and last request, the block order and the opponents played.
- Per turn and round (`turns.csv`, `rounds.csv`): moves, positions, their timing (including the
  browser's reaction times) and outcomes; per block (`surveys.csv`): the survey answers.
- `withdrawals.csv`: for each withdrawn participant only their code, when, the reason the
  experimenter typed and how many rows were deleted.

## Files

- `rounds.csv`, `turns.csv`, `surveys.csv`, `participants.csv`: the study's exports, of the
  participants above (column `participant_status` / `status`: finished, active or abandoned).
- `analysis/`: the rows the analysis reads, and the study's funnel (`funnel.csv`: who got
  how far, the withdrawn where they stopped).
- `protocol.json`: the study's protocol, every field (its sha256 is the one above).
- `opponents.json`: per opponent type, the artefacts served (sha256, file, and the shipped
  opponents' manifest entry: type, φ, history, seed, episodes, metrics).
- `withdrawals.csv`: the withdrawal log.

## Software

{install_lines()}

{versions}
"""


def write_archive(
    out: BinaryIO,
    database_url: str,
    code: str,
    now: str,
    include_unfinished: bool,
    identifiers: bool = False,
) -> None:
    """The child process's job: the study's archive (ZIP, written as it goes) to ``out``: of
    the finished participants (``include_unfinished``: everybody), de-identified unless
    ``identifiers``."""
    moment = datetime.fromisoformat(now)

    def work(connection, study):
        folder = f"corridor-{study.code}"
        sums: dict[str, str] = {}
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:

            def entry(name: str) -> zipfile.ZipInfo:
                info = zipfile.ZipInfo(f"{folder}/{name}", date_time=moment.timetuple()[:6])
                info.compress_type = zipfile.ZIP_DEFLATED
                return info

            def add(name: str, write: Callable[[BinaryIO], object]) -> None:
                with archive.open(entry(name), "w", force_zip64=True) as file:
                    hashing = _Hashing(file)
                    write(hashing)
                sums[name] = hashing.sha256.hexdigest()

            def text(name: str, content: str) -> None:
                add(name, lambda f: f.write(content.encode()))

            keep = chosen(connection, study, include_unfinished)
            for kind in exports_of(study):
                add(
                    f"{kind}.csv",
                    lambda f, kind=kind: write_csv(
                        connection, study, kind, moment, f, keep, identifiers
                    ),
                )
            rounds, surveys = analysis_inputs(connection, study, moment, include_unfinished)
            add(ROUNDS, lambda f: f.write(rounds))
            funnel = funnel_csv(connection, study, moment)
            add(FUNNEL, lambda f: f.write(funnel))
            if surveys is not None:
                add(SURVEYS, lambda f: f.write(surveys))
            protocol = json.dumps(json.loads(study.protocol_json), indent=2, ensure_ascii=False)
            text("protocol.json", protocol + "\n")
            text("opponents.json", json.dumps(opponents_manifest(study), indent=2) + "\n")
            withdrawals = withdrawal_rows(connection, study)
            log = io.StringIO()
            csv.writer(log, lineterminator="\n").writerows([WITHDRAWAL_COLUMNS, *withdrawals])
            text("withdrawals.csv", log.getvalue())
            status = status_column(study, moment)
            counts = dict(
                connection.execute(
                    select(status, func.count())
                    .where(Participant.study_id == study.id, Participant.simulated.is_(False))
                    .group_by(status)
                ).all()
            )
            text(
                "README.md",
                readme(
                    study,
                    moment,
                    counts,
                    len(withdrawals),
                    include_unfinished,
                    surveys is not None,
                    identifiers,
                ),
            )
            archive.writestr(
                entry("SHA256SUMS"),
                "".join(f"{digest}  {name}\n" for name, digest in sums.items()),
            )

    _snapshot(database_url, code, work)
