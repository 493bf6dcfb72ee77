"""Loading study data: a CSV export (SPEC §4) or the study database, to one tidy validated frame.

Everything downstream trusts these frames, so every problem a user can fix is caught here and named
in a :class:`DataError` (the CLI turns it into a one-line message).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

# Levels in R's default (alphabetical) order, so treatment contrasts match lme4's.
OPPONENTS = ("neg_te", "non_te", "pos_te")
#: A block against another participant (two people in one corridor): an opponent level of the
#: rounds beside the agent types, first in R's order.
HUMAN = "human"
#: An adaptive block (issue 32; docs/types.md): its opponent followed the participant's inferred
#: type after a warm-up. A level of ``opponent`` only in a study that has adaptive blocks (then
#: R's reference level, so each agent type's coefficient reads against the adaptive block).
ADAPTIVE = "adaptive"
#: The most blocks a study has (three opponent types and an adaptive block).
MAX_BLOCKS = 6  # study_protocol.schema.MAX_BLOCKS (a test holds them equal)
PARTNER_KINDS = ("agent", "agent_fallback", "human")
CONDITIONS = ("collaboration", "competition")
OBJECTIVES = ("meet", "pass")
#: The protocol's default items, in the order tables and plots show them; a study may add its own
#: (they follow these, in the order the data first shows them).
SURVEY_ITEMS = (
    "intent_clarity",
    "predictability",
    "strategy_understanding",
    "enjoyment",
    "humanness",
)
ROUND_COLUMNS = (
    "participant_id",
    "opponent",
    "condition",
    "block_order",
    "round_index",
    "own_objective",
    "success",
)
#: Columns of a study with human blocks (issue 30): who sat across the corridor. Kept when present;
#: blank where there was no person (a model that reads them refuses blanks).
PARTNER_COLUMNS = ("partner_id", "partner_kind")
#: Columns of an in-person (robot) study's trials (issue 28; server/robot/export.py), kept when
#: present: the outcome as judged from the track (``success`` follows the final outcome, which
#: the experimenter may have changed) and whether the tracker lost the person for too long.
TRACK_COLUMNS = ("judged_outcome", "gap_too_long")
SURVEY_COLUMNS = ("participant_id", "opponent", "block_order", "item", "response")
# Tables the study database is expected to expose with exactly the CSV columns.
DB_ROUNDS_TABLE = "round_export"
DB_SURVEYS_TABLE = "survey_export"


class DataError(ValueError):
    """Input that the analysis cannot use, with a message naming the problem."""


def load_rounds(path: str | Path) -> pd.DataFrame:
    """Read a round-level CSV export and validate it."""
    return validate_rounds(_read_csv(path, "rounds"), source=str(path))


def load_surveys(path: str | Path) -> pd.DataFrame:
    """Read a long-form survey CSV (one row per item answer) and validate it."""
    return validate_surveys(_read_csv(path, "surveys"), source=str(path))


def load_from_db(url: str) -> tuple[pd.DataFrame, pd.DataFrame | None]:
    """Read rounds (and surveys, if present) from the study database's export tables.

    The database schema belongs to the server; its migrations define the views ``round_export``
    and ``survey_export`` with the CSV columns. A database without them gets a clear error.
    """
    try:
        import sqlalchemy
    except ImportError as error:  # pragma: no cover - sqlalchemy is a declared dependency
        raise DataError("reading --db needs SQLAlchemy") from error
    engine = None
    try:
        engine = sqlalchemy.create_engine(url)
        with engine.connect() as connection:
            inspector = sqlalchemy.inspect(connection)
            # The server exposes the export rows as views (migration 0002), so look at both.
            tables = set(inspector.get_table_names()) | set(inspector.get_view_names())
            if DB_ROUNDS_TABLE not in tables:
                raise DataError(
                    f"the database at {url} has no {DB_ROUNDS_TABLE!r} table: reading --db is not "
                    "supported until the study database exists; export the rounds as CSV and "
                    "use --rounds"
                )
            rounds = pd.read_sql_table(DB_ROUNDS_TABLE, connection)
            surveys = (
                pd.read_sql_table(DB_SURVEYS_TABLE, connection)
                if DB_SURVEYS_TABLE in tables
                else None
            )
    except sqlalchemy.exc.SQLAlchemyError as error:
        raise DataError(f"cannot read the database at {url}: {error.__class__.__name__}") from error
    except ImportError as error:  # the URL names a dialect whose driver is not installed
        raise DataError(f"cannot read the database at {url}: {error}") from error
    finally:
        if engine is not None:
            engine.dispose()
    source = f"{url} ({DB_ROUNDS_TABLE})"
    return validate_rounds(rounds, source), (
        None if surveys is None else validate_surveys(surveys, f"{url} ({DB_SURVEYS_TABLE})")
    )


def validate_rounds(frame: pd.DataFrame, source: str = "rounds") -> pd.DataFrame:
    """Return the SPEC §4 columns (and the partner columns, if any), typed, with categorical
    levels in R's order."""
    _require_columns(frame, ROUND_COLUMNS, source)
    rounds = frame.loc[:, list(ROUND_COLUMNS)].copy()
    _require_complete(rounds, source)
    rounds["participant_id"] = rounds["participant_id"].astype(str)
    opponent = _categorical(rounds["opponent"], (ADAPTIVE, HUMAN, *OPPONENTS), "opponent", source)
    # "adaptive" and "human" are levels only in a study that has such blocks (each would be
    # R's reference level)
    absent = [level for level in (ADAPTIVE, HUMAN) if not (opponent == level).any()]
    rounds["opponent"] = opponent.remove_categories(absent) if absent else opponent
    if "partner_id" in frame.columns:
        partner = frame["partner_id"]
        rounds["partner_id"] = partner.where(partner.isna(), partner.astype(str)).to_numpy()
    if "partner_kind" in frame.columns:
        kind = frame["partner_kind"]
        text = kind.astype(str).str.strip()
        listed = text.isin(PARTNER_KINDS)
        rounds["partner_kind"] = pd.Categorical(text.where(listed), PARTNER_KINDS)
        unknown = (~listed & kind.notna()).to_numpy()
        if unknown.any():
            raise DataError(
                f"{source} has unknown partner_kind level(s) "
                f"{', '.join(map(repr, sorted(set(kind[unknown].astype(str)))))}; expected "
                f"{', '.join(PARTNER_KINDS)}"
            )
    if "judged_outcome" in frame.columns:
        judged = frame["judged_outcome"]
        text = judged.astype(str).str.strip()
        blank = judged.isna().to_numpy() | (text == "").to_numpy()
        unknown = sorted(set(text[~blank]) - set(OBJECTIVES))
        if unknown:
            raise DataError(
                f"{source} has unknown judged_outcome level(s) {', '.join(map(repr, unknown))}; "
                f"expected {', '.join(OBJECTIVES)} or blank"
            )
        rounds["judged_outcome"] = pd.Categorical(text.where(~blank), OBJECTIVES)
    if "gap_too_long" in frame.columns:
        gap = frame["gap_too_long"]
        blank = gap.isna() | (gap.astype(str).str.strip() == "")
        rounds["gap_too_long"] = _integers(
            gap.where(~blank, 0), "gap_too_long", source, 0, 1
        ).to_numpy()
    rounds["condition"] = _categorical(rounds["condition"], CONDITIONS, "condition", source)
    rounds["own_objective"] = _categorical(
        rounds["own_objective"], OBJECTIVES, "own_objective", source
    )
    rounds["block_order"] = _integers(rounds["block_order"], "block_order", source, 1, MAX_BLOCKS)
    rounds["round_index"] = _integers(rounds["round_index"], "round_index", source, 0, None)
    rounds["success"] = _integers(rounds["success"], "success", source, 0, 1)
    return rounds.reset_index(drop=True)


def validate_surveys(frame: pd.DataFrame, source: str = "surveys") -> pd.DataFrame:
    """Return the survey columns, typed; responses must be on the 5-point scale, one per
    participant, opponent and item. A blank response is an item the participant left unanswered:
    its row is dropped (the analysis treats it as any missing answer), not refused. Any item key
    is accepted (experimenters add their own); the item column is categorical in the order of
    :func:`item_order`."""
    _require_columns(frame, SURVEY_COLUMNS, source)
    surveys = frame.loc[:, list(SURVEY_COLUMNS)].copy()
    response = surveys["response"]
    surveys = surveys[~(response.isna() | (response.astype(str).str.strip() == ""))]
    if surveys.empty:
        raise DataError(f"{source} holds no answers: every response is blank")
    _require_complete(surveys, source)
    surveys["participant_id"] = surveys["participant_id"].astype(str)
    opponent = _categorical(surveys["opponent"], (ADAPTIVE, HUMAN, *OPPONENTS), "opponent", source)
    absent = [level for level in (ADAPTIVE, HUMAN) if not (opponent == level).any()]
    surveys["opponent"] = opponent.remove_categories(absent) if absent else opponent
    items = surveys["item"].astype(str).str.strip()
    if (items == "").any():
        raise DataError(f"{source} has an empty item key")
    surveys["item"] = pd.Categorical(items, categories=item_order(items))
    surveys["block_order"] = _integers(surveys["block_order"], "block_order", source, 1, MAX_BLOCKS)
    surveys["response"] = _integers(surveys["response"], "response", source, 1, 5)
    # a study may have several human blocks (paired anew in each): one answer per block
    repeated = surveys.duplicated(["participant_id", "opponent", "block_order", "item"])
    if repeated.any():
        first = surveys[repeated].iloc[0]
        raise DataError(
            f"{source} holds {int(repeated.sum())} repeated answer(s), e.g. participant "
            f"{first['participant_id']} answered {first['item']} twice for {first['opponent']}; "
            "each participant rates each block's opponent once per item"
        )
    return surveys.reset_index(drop=True)


def item_order(items: pd.Series) -> list[str]:
    """The default items present, in their order, then any others in order of first appearance."""
    present = list(dict.fromkeys(items))
    return [i for i in SURVEY_ITEMS if i in present] + [i for i in present if i not in SURVEY_ITEMS]


def _read_csv(path: str | Path, what: str) -> pd.DataFrame:
    try:
        return pd.read_csv(path)
    except FileNotFoundError as error:
        raise DataError(f"{what} file not found: {path}") from error
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as error:
        raise DataError(f"{what} file {path} is not a readable CSV: {error}") from error


def _require_columns(frame: pd.DataFrame, columns: tuple[str, ...], source: str) -> None:
    missing = [name for name in columns if name not in frame.columns]
    if missing:
        raise DataError(f"{source} lacks the column(s) {', '.join(missing)}")
    if frame.empty:
        raise DataError(f"{source} holds no rows")


def _require_complete(frame: pd.DataFrame, source: str) -> None:
    for name, count in frame.isna().sum().items():
        if count:
            raise DataError(f"{source} has {count} empty value(s) in column {name}")


def _categorical(values: pd.Series, levels: tuple[str, ...], name: str, source: str) -> pd.Series:
    text = values.astype(str).str.strip()
    unknown = sorted(set(text) - set(levels))
    if unknown:
        raise DataError(
            f"{source} has unknown {name} level(s) {', '.join(map(repr, unknown))}; "
            f"expected {', '.join(levels)}"
        )
    return pd.Categorical(text, categories=levels)


def _integers(values: pd.Series, name: str, source: str, low: int, high: int | None) -> pd.Series:
    numbers = pd.to_numeric(values, errors="coerce")
    bad = numbers.isna() | (numbers != np.round(numbers)) | (numbers < low)
    if high is not None:
        bad |= numbers > high
    if bad.any():
        allowed = f"{low}..{high}" if high is not None else f"integers from {low}"
        example = values[bad].iloc[0]
        example = example.item() if hasattr(example, "item") else example  # 2, not np.int64(2)
        raise DataError(f"{source} column {name} must hold {allowed}; found {example!r}")
    return numbers.astype(np.int64)


def opponent_levels(column: pd.Series) -> list[str]:
    """The opponent levels of a validated frame's column (agents, and ``adaptive`` or ``human``
    where the study has such blocks), in its order; the agents for a plain column."""
    if isinstance(column.dtype, pd.CategoricalDtype):
        return [str(level) for level in column.cat.categories]
    return list(OPPONENTS)
