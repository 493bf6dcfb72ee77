"""Which agent does each participant play like? Type inference from the moves (issue 32).

For every participant and block, the log-likelihood of the participant's own moves under each
agent type playing the participant's seat (P1) against the opponent they faced: Non-TE is the
shipped P1 partner of that opponent, Pos-TE and Neg-TE the P1 agents trained against it
(:mod:`agents.p1_types`), ``random`` uniform play; any further P1 artefact may be added. A move is
scored in the state the participant saw — the objective, their own columns and the opponent's
columns so far, P1's view — with a lapse rate λ (``p = (1 − λ)·π + λ/3``) so a slip does not send
a likelihood to −∞. Timed-out turns are not the participant's choice and are left out; practice
rounds (block 0, random opponent) too. Uniform prior over the types; the posterior's uncertainty
is a bootstrap over rounds.

Beside it the transfer entropy between the two players' moves in both directions, measured from
the turns with the agents' definition (``TE = H(P−) − H(P+)``, :mod:`agents.te`): P+ is the
empirical distribution of a player's action given its own state (objective when known, turn,
own column) and the other's column, P− the same without the other's column. A plug-in estimate
from a short block is biased upward, so each comes with a permutation test (the other's column
shuffled among turns of the same own state) and the bias-corrected value TE − mean(null).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from agents.p1_types import TYPES, p1_policy
from agents.rules import ACTIONS, OBJECTIVES, TURNS
from agents.te import entropy_bits
from analysis.data import DataError
from analysis.likelihood import LAPSE, logmeanexp, moves_log_likelihood, posterior

TURN_COLUMNS = (
    "participant_id",
    "opponent",
    "block_order",
    "round_index",
    "turn_index",
    "participant_action",
    "opponent_action",
    "participant_x_before",
    "opponent_x_before",
    "timed_out",
)
PROBABILITY_COLUMNS = ("opponent_p_left", "opponent_p_straight", "opponent_p_right")
PERMUTATIONS = 200
BOOTSTRAP = 200


@dataclass
class RoundMoves:
    """One round's moves from the export, both players' columns before each turn."""

    participant_id: str
    block_order: int
    opponent: str
    round_index: int
    participant_x: list[int]  # column before turns 1..5
    opponent_x: list[int]
    participant_actions: list[str]
    opponent_actions: list[str]
    timed_out: list[bool]
    objective: str | None = None  # the participant's, from the rounds export
    opponent_objective: str | None = None
    artefact_sha256: str | None = None
    opponent_p: list[tuple[float, float, float]] | None = None


@dataclass
class Block:
    participant_id: str
    block_order: int
    opponent: str
    artefact_sha256: str | None
    rounds: list[RoundMoves] = field(default_factory=list)


# --- loading ---------------------------------------------------------------------------------


def load_turns(path: str | Path, rounds_path: str | Path | None = None) -> list[Block]:
    """Read a turns export (and, if given or found beside it, the rounds export) into blocks."""
    path = Path(path)
    turns = _read(path, "turns")
    if rounds_path is None and (path.parent / "rounds.csv").exists() and path.name != "rounds.csv":
        rounds_path = path.parent / "rounds.csv"
    rounds = _read(Path(rounds_path), "rounds") if rounds_path else None
    return blocks_from_frames(turns, rounds, source=str(path))


def _read(path: Path, what: str) -> pd.DataFrame:
    try:
        return pd.read_csv(path, dtype={"participant_id": str})
    except FileNotFoundError:
        raise DataError(f"{what} file not found: {path}") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as error:
        raise DataError(f"{what} file {path} is not a readable CSV: {error}") from None


def blocks_from_frames(
    turns: pd.DataFrame, rounds: pd.DataFrame | None = None, source: str = "turns"
) -> list[Block]:
    """Blocks of complete rounds from a turns frame, objectives and artefacts from ``rounds``."""
    missing = [c for c in TURN_COLUMNS if c not in turns.columns]
    if missing:
        raise DataError(f"{source} lacks the column(s) {', '.join(missing)} (a turns export?)")
    frame = turns[pd.to_numeric(turns["block_order"], errors="coerce") > 0].copy()
    if frame.empty:
        raise DataError(f"{source} holds no turns outside practice")
    for column in ("block_order", "round_index", "turn_index", "participant_x_before",
                   "opponent_x_before", "timed_out"):  # fmt: skip
        values = pd.to_numeric(frame[column], errors="coerce")
        if values.isna().any():
            raise DataError(f"{source} column {column} must hold whole numbers")
        frame[column] = values.astype(np.int64)
    for column in ("participant_action", "opponent_action"):
        bad = ~frame[column].isin(ACTIONS)
        if bad.any():
            raise DataError(
                f"{source} column {column} holds {frame.loc[bad, column].iloc[0]!r}; "
                f"expected one of {', '.join(ACTIONS)}"
            )
    frame["participant_id"] = frame["participant_id"].astype(str)
    key = ["participant_id", "block_order", "round_index", "turn_index"]
    repeated = frame.duplicated(key)
    if repeated.any():
        first = frame[repeated].iloc[0]
        raise DataError(
            f"{source} holds {int(repeated.sum())} repeated turn(s), e.g. participant "
            f"{first['participant_id']}, block {first['block_order']}, round "
            f"{first['round_index']}, turn {first['turn_index']}"
        )
    info = {}
    if rounds is not None:
        need = ("participant_id", "block_order", "round_index", "own_objective")
        lacking = [c for c in need if c not in rounds.columns]
        if lacking:
            raise DataError(f"the rounds export lacks the column(s) {', '.join(lacking)}")
        for row in rounds.itertuples(index=False):
            info[(str(row.participant_id), int(row.block_order), int(row.round_index))] = (
                row.own_objective,
                getattr(row, "opponent_objective", None),
                getattr(row, "artefact_sha256", None),
            )
    has_p = all(c in frame.columns for c in PROBABILITY_COLUMNS)
    blocks: dict[tuple[str, int], Block] = {}
    frame = frame.sort_values(["participant_id", "block_order", "round_index", "turn_index"])
    for (pid, order, index), g in frame.groupby(
        ["participant_id", "block_order", "round_index"], sort=False
    ):
        if list(g["turn_index"]) != list(range(1, TURNS + 1)):
            continue  # an unfinished round (a participant who left mid-round)
        objective, opponent_objective, sha = info.get((pid, order, index), (None, None, None))
        sha = sha if isinstance(sha, str) and sha else None
        moves = RoundMoves(
            pid, order, str(g["opponent"].iloc[0]), index,
            g["participant_x_before"].tolist(), g["opponent_x_before"].tolist(),
            g["participant_action"].tolist(), g["opponent_action"].tolist(),
            [bool(v) for v in g["timed_out"]],
            objective if objective in OBJECTIVES else None,
            opponent_objective if opponent_objective in OBJECTIVES else None,
            sha,
            [tuple(r) for r in g[list(PROBABILITY_COLUMNS)].to_numpy(float)] if has_p else None,
        )  # fmt: skip
        block = blocks.setdefault((pid, order), Block(pid, order, moves.opponent, sha))
        block.rounds.append(moves)
    if not blocks:
        raise DataError(f"{source} holds no complete round (5 turns) outside practice")
    for block in blocks.values():
        if block.artefact_sha256 is None:
            block.artefact_sha256 = identify_artefact(block)
    return list(blocks.values())


def identify_artefact(block: Block, rounds: int = 5) -> str | None:
    """The shipped opponent whose probabilities the export recorded (when rounds.csv is absent)."""
    from agents.opponent import shipped_artefacts

    sample = [r for r in block.rounds if r.opponent_p is not None][:rounds]
    if not sample:
        return None
    for info in shipped_artefacts(block.opponent if block.opponent in TYPES else None):
        policy = info.load()
        if all(_matches(policy, r) for r in sample):
            return info.sha256
    return None


def _matches(policy, r: RoundMoves) -> bool:
    objectives = [r.opponent_objective] if r.opponent_objective else list(OBJECTIVES)
    for objective in objectives:
        ok = True
        for t in range(TURNS):
            p = policy.probabilities(objective, r.opponent_x[: t + 1], r.participant_x[: t + 1])
            if not np.allclose(p, r.opponent_p[t], atol=1e-5):
                ok = False
                break
        if ok:
            return True
    return False


# --- likelihood ------------------------------------------------------------------------------


def round_log_likelihood(policy, r: RoundMoves, lapse: float = LAPSE) -> float:
    """log P(the participant's moves of a round | a P1 policy), objective mixed out if unknown.

    ``policy`` is None for uniform play. The state of turn t is P1's: the objective, the
    participant's columns before turns 1..t+1 (own path), the opponent's (other path).
    """
    return moves_log_likelihood(
        policy, r.objective, r.participant_x, r.opponent_x, r.participant_actions, r.timed_out,
        lapse,
    )  # fmt: skip


_logmeanexp = logmeanexp


def hypotheses(block: Block, extra: dict | None = None) -> dict:
    """The policy of each type for a block's opponent (None = uniform), plus ``extra`` ones."""
    out = {}
    for agent_type in TYPES:
        if agent_type == "random":
            out[agent_type] = None
        elif block.artefact_sha256 is None:
            raise DataError(
                f"participant {block.participant_id}, block {block.block_order}: the opponent is "
                "not known (give the rounds export with --rounds, or the turns' opponent "
                "probabilities)"
            )
        else:
            try:
                out[agent_type] = p1_policy(agent_type, block.artefact_sha256)
            except LookupError as error:
                raise DataError(
                    f"participant {block.participant_id}, block {block.block_order}: {error}"
                ) from None
    return {**out, **(extra or {})}


def block_log_likelihoods(block: Block, lapse: float = LAPSE, extra=None) -> pd.DataFrame:
    """Rounds x hypotheses: each round's log-likelihood under each hypothesis, against the
    opponent of that round (an adaptive block's changes at its switch: rounds.csv's
    ``artefact_sha256`` per round)."""
    by_opponent: dict = {}

    def policies_of(r: RoundMoves) -> dict:
        sha = r.artefact_sha256 or block.artefact_sha256
        if sha not in by_opponent:
            own = Block(block.participant_id, block.block_order, block.opponent, sha)
            by_opponent[sha] = hypotheses(own, extra)
        return by_opponent[sha]

    rows = []
    for r in block.rounds:
        policies = policies_of(r)
        rows.append({n: round_log_likelihood(p, r, lapse) for n, p in policies.items()})
    return pd.DataFrame(rows, columns=list(policies_of(block.rounds[0])))


def bootstrap(per_round: np.ndarray, draws: int, rng: np.random.Generator) -> dict:
    """Posterior when the rounds are resampled: 90 % interval per hypothesis, share closest."""
    n = per_round.shape[0]
    picks = rng.integers(n, size=(draws, n))
    post = posterior(per_round[picks].sum(axis=1))
    closest = np.bincount(post.argmax(axis=1), minlength=per_round.shape[1]) / draws
    low, high = np.quantile(post, [0.05, 0.95], axis=0)
    return {"low": low, "high": high, "closest_share": closest}


# --- transfer entropy from the moves ---------------------------------------------------------


def _codes(*columns: np.ndarray) -> np.ndarray:
    return np.unique(np.stack(columns, axis=1), axis=0, return_inverse=True)[1].ravel()


def _conditional_entropy(action: np.ndarray, state: np.ndarray) -> float:
    """H(action | state) in bits from counts: Σ_s p(s) H(P(action | s))."""
    joint = np.bincount(state * 3 + action, minlength=3 * (state.max() + 1)).reshape(-1, 3)
    n_s = joint.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = joint / n_s[:, None]
        terms = np.where(joint > 0, p * np.log2(p), 0.0)
    return float(-(terms.sum(axis=1) * n_s).sum() / n_s.sum())


def te_from_moves(action, own_state, other, permutations: int = PERMUTATIONS, rng=None) -> dict:
    """TE(other → player) = H(A | own state) − H(A | own state, other's column), in bits.

    ``action`` 0..2, ``own_state`` and ``other`` integer codes, one per move. The null shuffles
    ``other`` among moves of the same own state (each state keeps its columns, the link between
    them and the action is broken); p = (1 + #null ≥ observed) / (1 + permutations).
    """
    action, own_state, other = (np.asarray(v, np.int64) for v in (action, own_state, other))
    rng = rng or np.random.default_rng(0)
    h_minus = _conditional_entropy(action, own_state)
    observed = h_minus - _conditional_entropy(action, _codes(own_state, other))
    by_state = np.argsort(own_state, kind="stable")
    null = np.empty(permutations)
    for k in range(permutations):
        order = np.lexsort((rng.random(len(other)), own_state))
        shuffled = np.empty_like(other)
        shuffled[by_state] = other[order]
        null[k] = h_minus - _conditional_entropy(action, _codes(own_state, shuffled))
    if not permutations:
        return {"te": observed, "te_corrected": None, "null_mean": None, "p_value": None,
                "moves": len(action)}  # fmt: skip
    return {
        "te": observed,
        "te_corrected": observed - float(null.mean()),
        "null_mean": float(null.mean()),
        "p_value": float((1 + (null >= observed - 1e-12).sum()) / (1 + permutations)),
        "moves": len(action),
    }


def te_both_ways(rounds: Sequence[RoundMoves], permutations: int = PERMUTATIONS, seed: int = 0):
    """TE opponent → participant and participant → opponent over a set of rounds."""
    rng = np.random.default_rng(seed)
    rows = {"p": [], "o": []}
    for r in rounds:
        for t in range(TURNS):
            if r.timed_out[t]:
                continue  # not the participant's choice (the opponent's is, but keep them paired)
            objective = OBJECTIVES.index(r.objective) if r.objective else 2
            opp_objective = OBJECTIVES.index(r.opponent_objective) if r.opponent_objective else 2
            extra = (r.block_order,)
            rows["p"].append((ACTIONS.index(r.participant_actions[t]), objective, t,
                              r.participant_x[t], *extra, r.opponent_x[t]))  # fmt: skip
            rows["o"].append((ACTIONS.index(r.opponent_actions[t]), opp_objective, t,
                              r.opponent_x[t], *extra, r.participant_x[t]))  # fmt: skip
    out = {}
    for key, name in (("p", "opponent_to_participant"), ("o", "participant_to_opponent")):
        if not rows[key]:
            out[name] = None
            continue
        a = np.array(rows[key])
        out[name] = te_from_moves(a[:, 0], _codes(*a[:, 1:-1].T), a[:, -1], permutations, rng)
    return out


def te_check(p_plus: np.ndarray, p_minus: np.ndarray) -> float:
    """The agents' per-state definition H(P−) − H(P+) (:func:`agents.te.entropy_bits`)."""
    return entropy_bits(p_minus) - entropy_bits(p_plus)


# --- per participant -------------------------------------------------------------------------


def infer_types(
    blocks: Sequence[Block],
    lapse: float = LAPSE,
    permutations: int = PERMUTATIONS,
    draws: int = BOOTSTRAP,
    seed: int = 0,
    extra: dict | None = None,
) -> dict:
    """Per participant (and block) posterior over types, its uncertainty and TE both ways."""
    if not 0.0 < lapse < 1.0:
        raise DataError(f"the lapse rate must be between 0 and 1 (exclusive), not {lapse}")
    rng = np.random.default_rng(seed)
    by_participant: dict[str, list[Block]] = {}
    for block in blocks:
        by_participant.setdefault(block.participant_id, []).append(block)
    participants = []
    names = None
    for pid, own in by_participant.items():
        own.sort(key=lambda b: b.block_order)
        tables = [block_log_likelihoods(b, lapse, extra) for b in own]
        names = list(tables[0].columns)
        entries = []
        for block, table in zip(own, tables, strict=True):
            entries.append(
                {
                    "block_order": block.block_order,
                    "opponent": block.opponent,
                    "artefact_sha256": block.artefact_sha256,
                    **_summary(table.to_numpy(), names, draws, rng, _scored(block.rounds)),
                    "te": te_both_ways(block.rounds, permutations, int(rng.integers(2**31))),
                }
            )
        everything = np.vstack([t.to_numpy() for t in tables])
        rounds = [r for b in own for r in b.rounds]
        participants.append(
            {
                "participant_id": pid,
                **_summary(everything, names, draws, rng, _scored(rounds)),
                "te": te_both_ways(rounds, permutations, int(rng.integers(2**31))),
                "blocks": entries,
            }
        )
    return {
        "method": {
            "hypotheses": names,
            "prior": "uniform",
            "lapse": lapse,
            "bootstrap_draws": draws,
            "te_permutations": permutations,
            "seat": "p1",
        },
        "participants": participants,
        "share_closest": share_closest(participants, names),
    }


def _scored(rounds: Sequence[RoundMoves]) -> int:
    return sum(not out for r in rounds for out in r.timed_out)


def _summary(per_round: np.ndarray, names: list[str], draws: int, rng, moves: int) -> dict:
    total = per_round.sum(axis=0)
    post = posterior(total)
    boot = bootstrap(per_round, draws, rng)
    return {
        "posterior": dict(zip(names, post.round(6).tolist(), strict=True)),
        "closest": names[int(post.argmax())],
        "rounds": int(per_round.shape[0]),
        "moves": moves,
        "log_likelihood": dict(zip(names, total.round(4).tolist(), strict=True)),
        "log_likelihood_per_move": dict(
            zip(names, (total / max(moves, 1)).round(4).tolist(), strict=True)
        ),
        "posterior_interval_90": {
            n: [round(float(lo), 4), round(float(hi), 4)]
            for n, lo, hi in zip(names, boot["low"], boot["high"], strict=True)
        },
        "closest_bootstrap_share": dict(
            zip(names, boot["closest_share"].round(4).tolist(), strict=True)
        ),
    }


def share_closest(participants: list[dict], names: list[str], z: float = 1.959964) -> dict:
    """Share of participants closest to each type, with a Wilson 95 % interval."""
    n = len(participants)
    out = {}
    for name in names:
        k = sum(p["closest"] == name for p in participants)
        phat = k / n
        centre = (phat + z * z / (2 * n)) / (1 + z * z / n)
        half = z * math.sqrt(phat * (1 - phat) / n + z * z / (4 * n * n)) / (1 + z * z / n)
        out[name] = {"count": k, "share": phat, "ci95": [max(0.0, centre - half),
                                                        min(1.0, centre + half)]}  # fmt: skip
    return out


def to_frame(result: dict) -> pd.DataFrame:
    """One CSV row per participant (block ``all``) and per block."""
    rows = []
    for p in result["participants"]:
        for scope in [p, *p["blocks"]]:
            row = {
                "participant_id": p["participant_id"],
                "block_order": scope.get("block_order", "all"),
                "opponent": scope.get("opponent", "all"),
                "rounds": scope["rounds"],
                "closest": scope["closest"],
            }
            for name, value in scope["posterior"].items():
                row[f"posterior_{name}"] = value
            row["moves"] = scope["moves"]
            for name, value in scope["log_likelihood"].items():
                row[f"loglik_{name}"] = value
            for direction, te in scope["te"].items():
                for key in ("te", "te_corrected", "p_value"):
                    row[f"{key}_{direction}"] = None if te is None else te[key]
            rows.append(row)
    return pd.DataFrame(rows)


def plot_posteriors(result: dict, path: Path) -> Path:
    """:func:`posterior_figure`, written to ``path`` (PNG)."""
    import matplotlib.pyplot as plt

    fig = posterior_figure(result)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def posterior_figure(result: dict):
    """Stacked bars: each participant's posterior over the types, grouped by closest type."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = result["method"]["hypotheses"]
    colours = {"non_te": "tab:grey", "pos_te": "tab:blue", "neg_te": "tab:red",
               "random": "tab:olive"}  # fmt: skip
    people = sorted(
        result["participants"],
        key=lambda p: (names.index(p["closest"]), -p["posterior"][p["closest"]]),
    )
    fig, (ax, fit) = plt.subplots(
        2, 1, figsize=(max(6.0, 0.12 * len(people) + 2), 6.0), sharex=True,
        gridspec_kw={"height_ratios": [3, 2]},
    )  # fmt: skip
    x = np.arange(len(people))
    bottom = np.zeros(len(people))
    for name in names:
        values = np.array([p["posterior"][name] for p in people])
        ax.bar(x, values, bottom=bottom, width=0.9, label=_label(name),
               color=colours.get(name))  # fmt: skip
        bottom += values
    shares = result["share_closest"]
    title = ", ".join(
        f"{_label(n)} {100 * shares[n]['share']:.0f} % "
        f"[{100 * shares[n]['ci95'][0]:.0f}, {100 * shares[n]['ci95'][1]:.0f}]"
        for n in names
    )
    ax.set_title(f"Share of participants closest to each type (95 % CI)\n{title}", fontsize=8)
    ax.set_ylabel("posterior probability")
    ax.set_ylim(0, 1)
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    # How well each type fits, per scored move, against uniform keys (log 1/3): a "closest" type
    # barely above zero explains the moves little better than random keys.
    for name in names:
        gain = [p["log_likelihood_per_move"][name] - math.log(1 / 3) for p in people]
        fit.plot(x, gain, "o", ms=4, color=colours.get(name), label=_label(name))
    fit.axhline(0.0, color="black", lw=0.6)
    fit.set_ylabel("log-lik. per move\nminus random's (nats)", fontsize=8)
    fit.set_xlabel(f"participant ({len(people)}, grouped by closest type)")
    fit.set_xticks([])
    fig.tight_layout()
    return fig


def _label(name: str) -> str:
    return {"non_te": "Non-TE", "pos_te": "Pos-TE", "neg_te": "Neg-TE", "random": "Random"}.get(
        name, name
    )


def verdict(result: dict) -> str:
    """Does the paper's "typical human ≈ Non-TE" hold? *supported* when Non-TE's share of
    closest participants has a 95 % interval above every other type's; *not contradicted* when
    Non-TE is the most common type but the intervals overlap; *not supported* otherwise."""
    shares = result["share_closest"]
    names = result["method"]["hypotheses"]
    modal = max(names, key=lambda n: shares[n]["share"])
    others = [n for n in names if n != "non_te"]
    if "non_te" not in shares:
        return "cannot be judged (no Non-TE hypothesis)"
    if all(shares["non_te"]["ci95"][0] > shares[n]["ci95"][1] for n in others):
        return "**supported**"
    if all(shares["non_te"]["share"] > shares[n]["share"] for n in others):
        return "**not contradicted** (Non-TE is the most common type, but not clearly)"
    tied = [_label(n) for n in names if shares[n]["share"] == shares[modal]["share"]]
    return f"**not supported** (the most common type: {', '.join(tied)})"


def share_rows(result: dict) -> list[dict]:
    """Per type: how many participants it is closest for, that share with its 95 % interval,
    and the mean posterior."""
    shares = result["share_closest"]
    people = result["participants"]
    return [
        {
            "type": _label(n),
            "closest_for": shares[n]["count"],
            "share": shares[n]["share"],
            "ci95_low": shares[n]["ci95"][0],
            "ci95_high": shares[n]["ci95"][1],
            "mean_posterior": float(np.mean([p["posterior"][n] for p in people])),
        }
        for n in result["method"]["hypotheses"]
    ]


def method_text(result: dict) -> str:
    return (
        'The paper assumes that a Non-TE agent "would most accurately represent the typical '
        "human\". Each participant's moves were scored under each agent type playing their seat "
        "against the opponent they faced (Non-TE: the opponent's co-trained partner; Pos-/Neg-TE: "
        f"agents trained against it; random keys), lapse {result['method']['lapse']}, uniform "
        f"prior. {len(result['participants'])} participants."
    )


def findings(result: dict, plain: bool = False) -> list[str]:
    """The paragraphs after the table: TE measured from the turns, how much better than random
    keys the closest type fits, the verdict (``plain``: without Markdown's bold), the caution."""
    people = result["participants"]
    paragraphs = []
    te = [p["te"]["opponent_to_participant"] for p in people]
    te = [t for t in te if t and t["p_value"] is not None]
    if te:
        paragraphs.append(
            f"Transfer entropy from the opponent's position to the participant's move, measured "
            f"from the turns: mean {np.mean([t['te_corrected'] for t in te]):.3f} bits after the "
            f"permutation correction; {sum(t['p_value'] < 0.05 for t in te)} of {len(te)} "
            "participants with p < 0.05."
        )
    fit = [p["log_likelihood_per_move"][p["closest"]] - math.log(1 / 3) for p in people
           if "log_likelihood_per_move" in p]  # fmt: skip
    if fit:
        paragraphs.append(
            f"The closest type explains the moves by {np.mean(fit):.2f} nats per move more than "
            "random keys on average (0: no better)."
        )
    paragraphs += [
        f"The paper's \"typical human ≈ Non-TE\": {verdict(result)} in this study's data.".replace(
            "**", "" if plain else "**"
        ),
        "Caution (docs/types.md): the hypotheses are particular trained agents. Agents of the same "
        "types trained from other seeds were read as random, and among the three TE types as "
        "Non-TE (the softest policy), whatever their type: a Non-TE majority is weak evidence "
        "for the paper's assumption, and a random majority says the people play like none of "
        "these agents.",
    ]
    return paragraphs


def report_section(result: dict, figure: str | None = None) -> str:
    """The types section as Markdown (`corridor analyze report` renders the same parts as its
    table and figure: analysis.report.types_table)."""
    lines = [
        "## Which agent does each participant play like?",
        "",
        method_text(result),
        "",
        "| type | closest for | share (95 % CI) | mean posterior |",
        "|---|---:|---:|---:|",
    ]
    for row in share_rows(result):
        lines.append(
            f"| {row['type']} | {row['closest_for']} | {100 * row['share']:.0f} % "
            f"({100 * row['ci95_low']:.0f}–{100 * row['ci95_high']:.0f} %) | "
            f"{row['mean_posterior']:.2f} |"
        )
    for paragraph in findings(result):
        lines += ["", paragraph]
    if figure:
        lines += ["", f"![Posterior over agent types per participant]({figure})"]
    return "\n".join(lines) + "\n"
