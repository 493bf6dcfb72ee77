"""Simulation-based power of the paper's GLMM (SPEC §5). The paper: "a power analysis indicated that
a minimum of 24 participants was required to achieve 80 % statistical power"; this module says what
that needs and whether it holds.

Studies are drawn from stated effects (by default the paper's own table, tab:human-agent-glmm, with
an assumed participant SD of 0.35 and 100 rounds per block), refitted with the paper's GLMM, and a
test counts as a detection when its p is below alpha: each opponent contrast within a condition by
its Tukey-adjusted p (emmeans' family of three opponents), and the omnibus opponent test by its Type
II Wald χ² (car::Anova, the paper's "χ² = 9.624").

Common random numbers: the simulated study s is the first n participants of one endless seeded study
(``analysis.synthetic.nested_rounds``) whatever n and whatever the effects, so the estimates at
different sizes and effects differ by the design, not by fresh noise, and the power curve rises with
n (independent draws per size made the old table fall from 46 % at 18 to 40 % at 24).

The answers are searches, not a grid: the smallest n with the target power, and the effect that
``detect_at`` participants detect with it. Each fits one curve through every simulated point of its
test by binomial maximum likelihood, the large-sample shape with one free scale (a contrast's z is
normal with mean ∝ √n and ∝ the effect; the Wald χ² is non-central with λ ∝ n and ∝ the squared
effect), simulates where that curve crosses the target, refits, and stops once the crossing is a
simulated point (a few steps). The interval is Monte-Carlo only: the curve refitted to BOOTSTRAP
resamples of the simulated studies (the points share their studies, so studies are resampled, not
points), and the 2.5 and 97.5 percentiles of its answers. It says how precisely the simulation
located the answer, not how uncertain the assumed effects are; when they are a study's own
estimates, ``caveat`` says so.

A simulated study whose fit fails is counted, not fatal: small settings draw samples whose estimates
do not exist (complete separation) or whose fit does not converge. Power is the share of detections
among the fits that worked, with its Monte-Carlo standard error sqrt(p (1 - p) / fits). (Many
failures mean the design itself is too small: power among the rest then flatters it.)
"""

from __future__ import annotations

import functools
import itertools
import json
import math
import multiprocessing
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import optimize, stats

from analysis.anova import wald_tests
from analysis.contrasts import tukey_critical_value as _tukey_uncached
from analysis.data import CONDITIONS, OPPONENTS, DataError
from analysis.glmm import Model, Results
from analysis.synthetic import StudyEffects, nested_rounds

#: The omnibus test of opponent (Type II Wald χ², df 2), as a column of the power table.
OMNIBUS = ("any", "opponent (Wald χ²)")
#: The tests by name: each contrast "condition: a - b" (emmeans' order), then the omnibus test.
CONTRASTS = tuple(
    f"{c}: {a} - {b}" for c in CONDITIONS for a, b in itertools.combinations(OPPONENTS, 2)
)
OMNIBUS_TEST = "omnibus: opponent (Wald χ²)"
TESTS = (*CONTRASTS, OMNIBUS_TEST)
#: The paper's Table tab:human-agent-glmm (26 participants): each contrast's log-odds and z. The
#: defaults of StudyEffects give these estimates (tests/analysis/test_power.py checks it).
PAPER_TABLE = {
    "collaboration: neg_te - non_te": (-0.14, -1.71),
    "collaboration: neg_te - pos_te": (-0.22, -2.65),
    "collaboration: non_te - pos_te": (-0.08, -0.94),
    "competition: neg_te - non_te": (0.01, 0.13),
    "competition: neg_te - pos_te": (-0.14, -1.68),
    "competition: non_te - pos_te": (-0.15, -1.80),
}
PAPER_PARTICIPANTS = 26
#: Sizes the search considers.
MIN_PARTICIPANTS, MAX_PARTICIPANTS = 2, 200
#: Effects searched: contrasts up to this many log-odds (OR 1/20 to 20).
MAX_LOG_ODDS = 3.0
_SEARCH_STEPS = 5
# A search stops once the curve's crossing is within 5 % of a simulated size or effect: closer
# points would differ by less than the Monte-Carlo error of 200 studies (±2.8 points at 80 %).
_TOLERANCE = 0.05


def _close(participants: int) -> int:
    return max(1, int(_TOLERANCE * participants))


def effects_from_fit(results: Results) -> StudyEffects:
    """The generator's effects read off a fitted GLMM (treatment coding, Neg-TE the reference)."""
    b = results.params
    reference = results.model.opponents[0]

    def coefficient(name: str) -> float:
        return float(b.get(name, 0.0))

    return StudyEffects(
        intercept=coefficient("(Intercept)"),
        opponent={o: 0.0 if o == reference else coefficient(f"opponent{o}") for o in OPPONENTS},
        competition=coefficient("conditioncompetition"),
        competition_by_opponent={
            o: 0.0 if o == reference else coefficient(f"opponent{o}:conditioncompetition")
            for o in OPPONENTS
        },
        block_order=coefficient("block_order"),
        participant_sd=float(results.sd_participant),
    )


def effects_from_file(path: Path) -> StudyEffects:
    """Effects from JSON holding any of StudyEffects' fields (the rest keep their defaults)."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise DataError(f"{path} does not exist") from None
    except json.JSONDecodeError as error:
        raise DataError(f"{path} is not JSON: {error}") from None
    known = {f.name for f in fields(StudyEffects)}
    unknown = sorted(set(data) - known) if isinstance(data, dict) else None
    if unknown is None or unknown:
        raise DataError(f"{path}: expected an object with keys among {sorted(known)}")
    for key in ("opponent", "competition_by_opponent"):
        if key in data and set(data[key]) != set(OPPONENTS):
            raise DataError(f"{path}: {key} must give every opponent: {list(OPPONENTS)}")
    return StudyEffects(**data)


def _column(test: str) -> tuple[str, str]:
    return OMNIBUS if test == OMNIBUS_TEST else tuple(test.split(": ", 1))


def _condition_etas(effects: StudyEffects, condition: str) -> np.ndarray:
    """Each opponent's log-odds in the condition, less what all three share."""
    eta = np.array([effects.opponent[o] for o in OPPONENTS])
    if condition == CONDITIONS[1]:
        eta = eta + np.array([effects.competition_by_opponent[o] for o in OPPONENTS])
    return eta


def contrast_value(effects: StudyEffects, test: str) -> float:
    """The true log-odds of a contrast "condition: a - b" under the effects."""
    condition, pair = test.split(": ", 1)
    a, b = pair.split(" - ")
    eta = _condition_etas(effects, condition)
    return float(eta[OPPONENTS.index(a)] - eta[OPPONENTS.index(b)])


def _with_etas(effects: StudyEffects, condition: str, eta: np.ndarray) -> StudyEffects:
    """The effects with the condition's opponent log-odds replaced, the other condition's kept."""
    opponent, by_opponent = dict(effects.opponent), dict(effects.competition_by_opponent)
    other = _condition_etas(effects, CONDITIONS[1])
    for i, o in enumerate(OPPONENTS):
        if condition == CONDITIONS[0]:
            opponent[o] = float(eta[i])
            by_opponent[o] = float(other[i] - eta[i])  # competition stays as it was
        else:
            by_opponent[o] = float(eta[i] - opponent[o])
    return replace(effects, opponent=opponent, competition_by_opponent=by_opponent)


def set_contrasts(effects: StudyEffects, stated: Sequence[tuple[str, float]]) -> StudyEffects:
    """The effects changed as little as possible (least squares on the opponents' log-odds within
    each condition) to give every stated contrast its log-odds; stated contrasts that contradict
    each other (a - b and b - c fix a - c) are refused."""
    for condition in CONDITIONS:
        rows, values = [], []
        for test, value in stated:
            if test.split(": ", 1)[0] != condition:
                continue
            a, b = test.split(": ", 1)[1].split(" - ")
            row = np.zeros(len(OPPONENTS))
            row[OPPONENTS.index(a)], row[OPPONENTS.index(b)] = 1.0, -1.0
            rows.append(row)
            values.append(value)
        if not rows:
            continue
        a, v = np.array(rows), np.array(values)
        eta = _condition_etas(effects, condition)
        eta = eta + np.linalg.pinv(a) @ (v - a @ eta)
        if np.max(np.abs(a @ eta - v)) > 5e-3:
            raise DataError(
                f"the stated {condition} contrasts contradict each other: a - b and b - c fix "
                "a - c (state at most two per condition, or three that add up)"
            )
        effects = _with_etas(effects, condition, eta)
    return effects


def scale_effects(effects: StudyEffects, factor: float) -> StudyEffects:
    """Every opponent difference within each condition times ``factor`` (their mean kept)."""
    for condition in CONDITIONS:
        eta = _condition_etas(effects, condition)
        effects = _with_etas(effects, condition, eta.mean() + factor * (eta - eta.mean()))
    return effects


_EFFECT = re.compile(
    r"^\s*(?P<condition>\w+)\s*:\s*(?P<a>\w+)\s*-\s*(?P<b>\w+)\s*=\s*"
    r"(?P<unit>or|log-odds|logodds)\s*(?P<value>\S+)\s*$",
    re.IGNORECASE,
)


def parse_effect(text: str) -> tuple[str, float]:
    """A stated effect, "collaboration: neg_te - pos_te = OR 0.80" or "... = log-odds -0.22", as
    (test, log-odds); "pos_te - neg_te" is the same contrast with the sign turned."""
    match = _EFFECT.match(text)
    if not match:
        raise DataError(
            f"not an effect: {text!r}; write it as 'collaboration: neg_te - pos_te = OR 0.80' or "
            "'competition: non_te - pos_te = log-odds -0.15'"
        )
    condition, a, b = match["condition"].lower(), match["a"].lower(), match["b"].lower()
    if condition not in CONDITIONS:
        raise DataError(f"{text!r}: the condition is one of {list(CONDITIONS)}, not {condition!r}")
    for name in (a, b):
        if name not in OPPONENTS:
            raise DataError(f"{text!r}: the opponents are {list(OPPONENTS)}, not {name!r}")
    if a == b:
        raise DataError(f"{text!r}: a contrast compares two different opponents")
    try:
        value = float(match["value"])
    except ValueError:
        raise DataError(f"{text!r}: {match['value']!r} is not a number") from None
    if match["unit"].lower() == "or":
        if not value > 0:
            raise DataError(f"{text!r}: an odds ratio is above 0")
        value = math.log(value)
    if not math.isfinite(value):
        raise DataError(f"{text!r}: the effect must be finite")
    if OPPONENTS.index(a) > OPPONENTS.index(b):
        a, b, value = b, a, -value
    return f"{condition}: {a} - {b}", value


def parse_test(text: str) -> str:
    """A test by name: "omnibus" or a contrast such as "collaboration: neg_te - pos_te" (the
    opponents in either order)."""
    if text.strip().lower() in ("omnibus", OMNIBUS_TEST.lower()):
        return OMNIBUS_TEST
    match = re.match(r"^\s*(\w+)\s*:\s*(\w+)\s*-\s*(\w+)\s*$", text.lower())
    if match:
        condition, *pair = match.groups()
        if condition in CONDITIONS and set(pair) <= set(OPPONENTS) and pair[0] != pair[1]:
            a, b = sorted(pair, key=OPPONENTS.index)
            return f"{condition}: {a} - {b}"
    raise DataError(f"unknown test {text!r}: 'omnibus' or one of {list(CONTRASTS)}")


def largest_contrast(effects: StudyEffects) -> str:
    """The contrast with the largest true log-odds (in size) under the effects."""
    return max(CONTRASTS, key=lambda test: abs(contrast_value(effects, test)))


# --- simulation ---------------------------------------------------------------------------------


def _contrast_weights(names: list[str]) -> np.ndarray:
    """Rows of L: each contrast of CONTRASTS as weights on the GLMM's coefficients (treatment
    coding, lme4's names; block order cancels within a condition)."""
    weights = np.zeros((len(CONTRASTS), len(names)))
    for row, test in enumerate(CONTRASTS):
        condition, pair = test.split(": ", 1)
        for opponent, sign in zip(pair.split(" - "), (1.0, -1.0), strict=True):
            terms = [f"opponent{opponent}"]
            if condition == CONDITIONS[1]:
                terms.append(f"opponent{opponent}:condition{CONDITIONS[1]}")
            for term in terms:
                if term in names:  # the reference opponent has no coefficient
                    weights[row, names.index(term)] += sign
    return weights


def study_statistics(results: Results) -> tuple[np.ndarray, np.ndarray, float]:
    """A fit's contrast estimates and SEs (in CONTRASTS' order, as emmeans gives them) and the
    omnibus Wald χ²."""
    weights = _contrast_weights(list(results.params.index))
    cov = results.cov_params().to_numpy()
    estimates = weights @ results.params.to_numpy()
    ses = np.sqrt(np.einsum("ij,jk,ik->i", weights, cov, weights))
    chisq = float(wald_tests(results).set_index("term").loc["opponent", "chisq"])
    return estimates, ses, chisq


def _simulate(task) -> tuple[int, list, float]:
    """Fit the simulated studies of one chunk: per study None (inestimable), False (not
    converged) or its statistics."""
    index, n, rounds_per_block, effects, seed, studies = task
    start = time.process_time()
    out = []
    for study in studies:
        rounds = nested_rounds(n, rounds_per_block, effects, seed=(seed, study))
        try:
            results = Model(rounds).fit()
        except DataError:  # the sample's estimates do not exist (complete separation)
            out.append(None)
            continue
        out.append(study_statistics(results) if results.converged else False)
    return index, out, time.process_time() - start


@dataclass(frozen=True)
class Point:
    """The simulated studies of one design: ``participants`` under ``effects``. Row s is study s
    (the same stream at every design); a failed fit's row is NaN."""

    participants: int
    effects: StudyEffects
    estimates: np.ndarray  # sims x CONTRASTS
    ses: np.ndarray
    chisq: np.ndarray  # sims
    inestimable: int
    not_converged: int

    @property
    def fits(self) -> int:
        return int(np.isfinite(self.chisq).sum())

    def outcomes(self, test: str, alpha: float) -> np.ndarray:
        """Per study: 1.0 when the test's p is below alpha, 0.0 when not, NaN for a failed fit."""
        if test == OMNIBUS_TEST:
            hit = self.chisq > stats.chi2.isf(alpha, len(OPPONENTS) - 1)
        else:
            # Tukey's p < alpha exactly when |z| exceeds the Tukey critical value at 1 - alpha.
            i = CONTRASTS.index(test)
            with np.errstate(invalid="ignore"):
                z = self.estimates[:, i] / self.ses[:, i]
            hit = np.abs(z) > tukey_critical_value(len(OPPONENTS), 1 - alpha)
        return np.where(np.isfinite(self.chisq), hit.astype(float), np.nan)

    def hits(self, test: str, alpha: float) -> int:
        return int(np.nansum(self.outcomes(test, alpha)))

    def power(self, test: str, alpha: float) -> float:
        return self.hits(test, alpha) / self.fits if self.fits else math.nan

    def mcse(self, test: str, alpha: float) -> float:
        p = self.power(test, alpha)
        return math.sqrt(p * (1 - p) / self.fits) if self.fits else math.nan


def _key(effects: StudyEffects) -> str:
    return json.dumps(asdict(effects), sort_keys=True)


class Simulator:
    """Simulates and caches designs with common random numbers: study s of every design is drawn
    from the stream (seed, s). ``jobs`` worker processes share the fits."""

    def __init__(self, sims: int, rounds_per_block: int, seed: int, jobs: int = 1,
                 on_fits: Callable[[int], None] | None = None):  # fmt: skip
        self.sims, self.rounds_per_block, self.seed = sims, rounds_per_block, seed
        self.jobs, self.on_fits = max(1, jobs), on_fits
        self.points: dict[tuple[int, str], Point] = {}
        self.fit_seconds = 0.0
        self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *_):
        if self._pool is not None:
            self._pool.close()
            self._pool.join()
            self._pool = None

    @property
    def fits(self) -> int:
        return len(self.points) * self.sims

    def evaluate(self, participants: int, effects: StudyEffects) -> Point:
        key = (participants, _key(effects))
        if key not in self.points:
            self.points[key] = self._run(participants, effects)
        return self.points[key]

    def _run(self, participants: int, effects: StudyEffects) -> Point:
        size = max(1, math.ceil(self.sims / (4 * self.jobs)))
        chunks = [range(i, min(i + size, self.sims)) for i in range(0, self.sims, size)]
        tasks = [
            (i, participants, self.rounds_per_block, effects, self.seed, list(chunk))
            for i, chunk in enumerate(chunks)
        ]
        if self.jobs > 1 and self._pool is None:
            self._pool = multiprocessing.get_context("fork").Pool(self.jobs)
        done = {}
        results = (
            self._pool.imap_unordered(_simulate, tasks) if self._pool else map(_simulate, tasks)
        )
        for index, out, seconds in results:
            done[index] = out
            self.fit_seconds += seconds
            if self.on_fits:
                self.on_fits(len(out))
        studies = [s for i in range(len(chunks)) for s in done[i]]
        missing = (np.full(len(CONTRASTS), np.nan), np.full(len(CONTRASTS), np.nan), np.nan)
        filled = [s if s else missing for s in studies]
        return Point(
            participants,
            effects,
            np.array([s[0] for s in filled]),
            np.array([s[1] for s in filled]),
            np.array([s[2] for s in filled], dtype=float),
            sum(s is None for s in studies),
            sum(s is False for s in studies),
        )


# --- curves and searches ------------------------------------------------------------------------


@functools.lru_cache(maxsize=64)
def tukey_critical_value(n_means: int, level: float) -> float:
    """The studentized-range critical value, cached: each costs ~10 ms and the curve fits and
    their bootstrap ask for the same one thousands of times."""
    return _tukey_uncached(n_means, level)


def _power_of(test: str, alpha: float, ncp: np.ndarray) -> np.ndarray:
    """Large-sample power at a non-centrality: a contrast's |z| beyond the Tukey critical value
    (z ~ N(ncp, 1)), or the Wald χ² beyond its critical value (χ²(df 2, λ = ncp))."""
    ncp = np.asarray(ncp, dtype=float)
    if test == OMNIBUS_TEST:
        df = len(OPPONENTS) - 1
        return stats.ncx2.sf(stats.chi2.isf(alpha, df), df, np.maximum(ncp, 1e-12))
    c = tukey_critical_value(len(OPPONENTS), 1 - alpha)
    return stats.norm.sf(c - ncp) + stats.norm.cdf(-c - ncp)


@functools.lru_cache(maxsize=256)
def _ncp_needed(test: str, alpha: float, power: float) -> float:
    return optimize.brentq(lambda x: _power_of(test, alpha, x) - power, 0.0, 1e4)


@dataclass(frozen=True)
class Curve:
    """power = _power_of(test, scale * g(x)) fitted through simulated points (x, hits, fits) by
    binomial maximum likelihood: g(n) = sqrt(n) or n (size), g(effect) = |effect| or effect^2
    (a contrast's log-odds or the omnibus test's factor)."""

    test: str
    alpha: float
    g: Callable[[float], float]
    scale: float

    @classmethod
    def fit(cls, test: str, alpha: float, g: Callable, points: Sequence[tuple[float, int, int]]):
        x = np.array([g(p[0]) for p in points], dtype=float)
        hits = np.array([p[1] for p in points], dtype=float)
        fits = np.array([p[2] for p in points], dtype=float)

        def minus_loglik(scale) -> np.ndarray:
            p = np.clip(_power_of(test, alpha, np.multiply.outer(scale, x)), 1e-12, 1 - 1e-12)
            return -np.sum(hits * np.log(p) + (fits - hits) * np.log1p(-p), axis=-1)

        # Power is flat (1) beyond these non-centralities at the largest point, and flat (alpha)
        # near 0: a log grid finds the slope between, a bounded search the optimum on it.
        top = (40.0 if test != OMNIBUS_TEST else 400.0) / max(x.max(), 1e-12)
        grid = np.r_[0.0, top * np.logspace(-6, 0, 241)]
        best = int(np.argmin(minus_loglik(grid)))
        low, high = grid[max(best - 1, 0)], grid[min(best + 1, len(grid) - 1)]
        search = optimize.minimize_scalar(
            lambda v: float(minus_loglik(v)),
            bounds=(low, high),
            method="bounded",
            options={"xatol": high * 1e-9},
        )
        return cls(test, alpha, g, float(search.x))

    def power(self, values) -> np.ndarray:
        return _power_of(self.test, self.alpha, self.scale * np.vectorize(self.g)(values))

    def g_needed(self, target: float, scale: float | None = None) -> float:
        """g(x) at which power reaches the target (inf when the scale is 0)."""
        scale = self.scale if scale is None else scale
        return _ncp_needed(self.test, self.alpha, target) / scale if scale > 0 else math.inf


#: Resamples of the simulated studies behind each Monte-Carlo interval.
BOOTSTRAP = 400


def _bootstrap_scales(test: str, alpha: float, g: Callable, line: Sequence[tuple[float, Point]],
                      seed: int) -> np.ndarray:  # fmt: skip
    """The curve's scale refitted to resamples of the studies. The points share their studies
    (common random numbers), so the studies, not the points, are what is resampled."""
    outcomes = np.array([p.outcomes(test, alpha) for _, p in line])  # points x studies
    rng = np.random.default_rng([seed, 29])
    scales = []
    for _ in range(BOOTSTRAP):
        drawn = outcomes[:, rng.integers(0, outcomes.shape[1], outcomes.shape[1])]
        fits = np.sum(np.isfinite(drawn), axis=1)
        points = [(x, h, f) for (x, _), h, f in zip(line, np.nansum(drawn, axis=1), fits,
                                                    strict=True) if f]  # fmt: skip
        scales.append(Curve.fit(test, alpha, g, points).scale if points else 0.0)
    return np.array(scales)


def _interval(values: Sequence[float]) -> tuple[float, float]:
    """The percentile 95 % interval (infinite ends allowed)."""
    ordered = np.sort(np.asarray(values, dtype=float))
    lo = ordered[math.floor(0.025 * (len(ordered) - 1))]
    hi = ordered[math.ceil(0.975 * (len(ordered) - 1))]
    return float(lo), float(hi)


def _size_g(test: str) -> Callable[[float], float]:
    return (lambda n: n) if test == OMNIBUS_TEST else math.sqrt


def _effect_g(test: str) -> Callable[[float], float]:
    return (lambda k: k * k) if test == OMNIBUS_TEST else abs


@dataclass(frozen=True)
class SizeNeeded:
    """The smallest number of participants with the target power, for one test."""

    test: str
    target: float
    participants: int | None  # None: not reached by the largest size searched
    low: int | None  # Monte-Carlo 95 % interval
    high: int | None  # None: unbounded (the simulation cannot rule out no power at all)
    checked_participants: int  # the simulated size nearest the answer
    checked_power: float
    checked_mcse: float


@dataclass(frozen=True)
class EffectDetected:
    """The effect that ``participants`` detect with the target power, for one test: a contrast's
    log-odds (sign as stated), or for the omnibus test a factor on every opponent difference."""

    test: str
    participants: int
    target: float
    value: float | None  # None: not reached within MAX_LOG_ODDS (or nothing to scale)
    low: float | None  # Monte-Carlo 95 % interval
    high: float | None
    odds_ratio: float | None  # of the contrast (for the omnibus test: of its largest contrast)
    odds_ratio_low: float | None
    odds_ratio_high: float | None
    largest_contrast: str | None  # the omnibus test's: the contrast its factor is shown on
    checked_value: float | None  # the simulated effect nearest the answer
    checked_power: float
    checked_mcse: float


def search_size(sim: Simulator, test: str, effects: StudyEffects, alpha: float, target: float,
                max_participants: int = MAX_PARTICIPANTS) -> SizeNeeded:  # fmt: skip
    """Simulate where the curve through the simulated sizes crosses the target, refit, repeat
    until the crossing is within 5 % of a simulated size; the interval from resampled studies."""
    g = _size_g(test)

    def line() -> list[tuple[float, Point]]:
        here = [p for (_, key), p in sim.points.items() if key == _key(effects) and p.fits]
        return [(p.participants, p) for p in sorted(here, key=lambda p: p.participants)]

    def fitted() -> Curve:
        return Curve.fit(test, alpha, g, [(x, p.hits(test, alpha), p.fits) for x, p in line()])

    def needed(curve: Curve, scale: float | None = None) -> float:
        n = _size_from(curve.g_needed(target, scale), test)
        return max(math.ceil(n - 1e-9), MIN_PARTICIPANTS) if math.isfinite(n) else math.inf

    for _ in range(_SEARCH_STEPS):
        largest = max(x for x, _ in line())
        # At most four times the largest size simulated per step: a curve through points of
        # little power extrapolates poorly.
        guess = int(min(needed(fitted()), 4 * largest, max_participants))
        if any(abs(guess - x) <= _close(guess) for x, _ in line()):
            break
        sim.evaluate(guess, effects)
    curve = fitted()
    scales = _bootstrap_scales(test, alpha, g, line(), sim.seed)
    low, high = _interval([needed(curve, v) for v in scales])
    answer = needed(curve)

    def within(n: float) -> int | None:
        return int(n) if n <= max_participants else None

    near = min(line(), key=lambda xp: abs(xp[0] - min(answer, max_participants)))[1]
    return SizeNeeded(
        test, target, within(answer), within(low), within(high),
        near.participants, near.power(test, alpha), near.mcse(test, alpha),
    )  # fmt: skip


def _size_from(g_value: float, test: str) -> float:
    return g_value if test == OMNIBUS_TEST else g_value**2


def search_effect(sim: Simulator, test: str, effects: StudyEffects, participants: int,
                  alpha: float, target: float) -> EffectDetected:  # fmt: skip
    """The same search along the effect at a fixed size: a contrast's log-odds (the others
    changed as little as possible, see set_contrasts) or a factor on every opponent difference."""
    omnibus = test == OMNIBUS_TEST
    shown = largest_contrast(effects) if omnibus else test
    base = 1.0 if omnibus else contrast_value(effects, test)
    if omnibus and abs(contrast_value(effects, shown)) < 1e-12:
        nan = math.nan
        return EffectDetected(test, participants, target, *[None] * 7, None, nan, nan)
    sign = -1.0 if base < 0 else 1.0

    def design(x: float) -> StudyEffects:
        return scale_effects(effects, x) if omnibus else set_contrasts(effects, [(test, x)])

    tried: dict[float, Point] = {}
    if abs(base) > 1e-12:
        tried[base] = sim.evaluate(participants, effects)
    else:  # no effect to start from: a small one
        tried[0.2] = sim.evaluate(participants, design(0.2))
    g = _effect_g(test)
    # Effects beyond MAX_LOG_ODDS (OR 20) are not searched: "not reached" instead.
    bound = MAX_LOG_ODDS / (abs(contrast_value(effects, shown)) if omnibus else 1.0)

    def line() -> list[tuple[float, Point]]:
        return [(x, p) for x, p in sorted(tried.items()) if p.fits]

    def fitted() -> Curve:
        return Curve.fit(test, alpha, g, [(x, p.hits(test, alpha), p.fits) for x, p in line()])

    def effect(curve: Curve, scale: float | None = None) -> float:
        """The effect with the target power; beyond the bound, infinite (with its sign)."""
        x = _effect_from(curve.g_needed(target, scale), test)
        return sign * (x if x <= bound else math.inf)

    for _ in range(_SEARCH_STEPS):
        # At most twice the largest effect tried per step: a curve through points of little
        # power extrapolates poorly.
        x = abs(effect(fitted()))
        x = sign * round(min(x, bound, 2 * max(abs(t) for t in tried)), 3)
        if any(abs(x - t) <= _TOLERANCE * abs(x) for t in tried):
            break
        tried[x] = sim.evaluate(participants, design(x))
    curve = fitted()
    scales = _bootstrap_scales(test, alpha, g, line(), sim.seed)
    low, high = _interval([effect(curve, v) for v in scales])
    value = effect(curve)

    def finite(x: float) -> float | None:
        return float(x) if math.isfinite(x) else None

    target_x = value if math.isfinite(value) else sign * bound
    checked = min(tried, key=lambda t: abs(t - target_x))
    point = tried[checked]

    def odds(x: float) -> float | None:
        if not math.isfinite(x):
            return None
        return float(np.exp(contrast_value(design(x), shown) if omnibus else x))

    or_low, or_high = odds(low), odds(high)
    if omnibus and contrast_value(effects, shown) < 0:  # its odds ratio falls as the factor rises
        or_low, or_high = or_high, or_low
    return EffectDetected(
        test, participants, target, finite(value), finite(low), finite(high), odds(value),
        or_low, or_high, shown if omnibus else None, checked, point.power(test, alpha),
        point.mcse(test, alpha),
    )  # fmt: skip


def _effect_from(g_value: float, test: str) -> float:
    return math.sqrt(g_value) if test == OMNIBUS_TEST else g_value


# --- the analysis -------------------------------------------------------------------------------


@dataclass
class PowerResult:
    effects: StudyEffects
    source: str  # where the effects come from, in words
    caveat: str | None  # when they are a study's own estimates
    sims: int
    rounds_per_block: int
    alpha: float
    target_power: float
    detect_at: int
    tests: tuple[str, ...]  # the tests searched
    sizes: tuple[int, ...]  # the table's
    table: pd.DataFrame  # participants x (condition, contrast) + OMNIBUS: detections / fits used
    mcse: pd.DataFrame  # the Monte-Carlo standard error of each power in ``table``
    converged: dict[int, int]  # fits used per size
    inestimable: dict[int, int]  # samples whose estimates do not exist (complete separation)
    not_converged: dict[int, int]
    at_detect: Point | None  # the effects as stated, at detect_at participants
    sizes_needed: list[SizeNeeded]
    effects_detected: list[EffectDetected]
    points: list[Point]  # every simulated design
    wall_seconds: float
    fit_seconds: float  # CPU seconds in the fits, over all workers
    max_participants: int = MAX_PARTICIPANTS  # the largest size the search simulates

    @property
    def fits(self) -> int:
        return len(self.points) * self.sims

    def _base_points(self) -> list[Point]:
        key = _key(self.effects)
        return sorted((p for p in self.points if _key(p.effects) == key),
                      key=lambda p: p.participants)  # fmt: skip

    def to_json(self) -> dict:
        return {
            "effects": asdict(self.effects),
            "source": self.source,
            "caveat": self.caveat,
            "contrasts_log_odds": {t: contrast_value(self.effects, t) for t in CONTRASTS},
            "sims": self.sims,
            "rounds_per_block": self.rounds_per_block,
            "alpha": self.alpha,
            "target_power": self.target_power,
            "detect_at": self.detect_at,
            "tests": list(self.tests),
            "sizes": list(self.sizes),
            "power": [
                {
                    "participants": int(n),
                    "condition": c,
                    "contrast": k,
                    "power": _number(v),
                    "mcse": _number(self.mcse.loc[n, (c, k)]),
                }
                for n, row in self.table.iterrows()
                for (c, k), v in row.items()
            ],
            "converged": {str(k): v for k, v in self.converged.items()},
            "failed": {
                str(n): {"inestimable": self.inestimable[n], "not_converged": self.not_converged[n]}
                for n in self.sizes
            },
            "power_at_detect": None
            if self.at_detect is None
            else {t: _rate(self.at_detect, t, self.alpha) for t in TESTS},
            "sizes_needed": [_plain(asdict(s)) for s in self.sizes_needed],
            "effects_detected": [_plain(asdict(e)) for e in self.effects_detected],
            "simulated": [
                {
                    "participants": p.participants,
                    "contrasts_log_odds": {t: contrast_value(p.effects, t) for t in CONTRASTS},
                    "fits": p.fits,
                    "inestimable": p.inestimable,
                    "not_converged": p.not_converged,
                    "power": {t: _rate(p, t, self.alpha) for t in TESTS},
                }
                for p in self.points
            ],
            "fits": self.fits,
            "max_participants": self.max_participants,
            "wall_seconds": round(self.wall_seconds, 2),
            "fit_seconds": round(self.fit_seconds, 2),
        }

    def summary(self) -> str:
        """The answers in sentences: power at detect_at, the n needed, the effect detected, the
        caveat, and what this says about the paper's 24 for 80 %."""
        a, target = self.alpha, f"{100 * self.target_power:.0f} %"
        design = (
            f"{self.sims} simulated studies per design, {self.rounds_per_block} rounds per block, "
            f"participant SD {self.effects.participant_sd:g}, alpha {a:g}"
        )
        lines = [f"Effects: {self.source}. {design}."]
        if self.at_detect is not None:
            shown = ", ".join(f"{_name(t)} {_pct(self.at_detect, t, a)}" for t in self.tests)
            lines.append(f"Power at {self.detect_at} participants: {shown}.")
        for s in self.sizes_needed:
            if s.participants is None:
                lines.append(
                    f"Smallest n for {target} power, {_name(s.test)}: not reached by "
                    f"{self.max_participants} participants (simulated at {s.checked_participants}: "
                    f"{100 * s.checked_power:.0f} % ± {100 * s.checked_mcse:.1f})."
                )
                continue
            high = f"over {self.max_participants}" if s.high is None else str(s.high)
            lines.append(
                f"Smallest n for {target} power, {_name(s.test)}: {s.participants} participants "
                f"(Monte-Carlo 95 % interval {s.low}–{high}; simulated at "
                f"{s.checked_participants}: {100 * s.checked_power:.1f} % ± "
                f"{100 * s.checked_mcse:.1f})."
            )
        for e in self.effects_detected:
            lines.append(f"Effect {e.participants} participants detect with {target} power, "
                         f"{_name(e.test)}: {_effect_text(e, self.effects)}.")  # fmt: skip
        if self.caveat:
            lines.append(f"Caveat: {self.caveat}")
        verdict = self.paper_verdict()
        if verdict:
            lines.append(verdict)
        return "\n".join(lines)

    def paper_verdict(self) -> str | None:
        """With the paper's effects, 24 participants and 80 %: does the paper's claim hold?"""
        paper_design = self.detect_at == 24 and self.rounds_per_block == 100
        # the table as it is: stated effects (a source with "; stated: ...") are another question
        as_it_is = self.source.startswith(PAPER_SOURCE) and "; stated: " not in self.source
        if not (as_it_is and paper_design
                and self.target_power == 0.8 and self.at_detect is not None):  # fmt: skip
            return None
        parts = []
        for test in self.tests:
            power = self.at_detect.power(test, self.alpha)
            needed = next((s for s in self.sizes_needed if s.test == test), None)
            found = next((e for e in self.effects_detected if e.test == test), None)
            text = f"{_name(test)} has {100 * power:.0f} % at 24"
            if needed and needed.participants:
                text += f" and needs {needed.participants} for 80 %"
            if found and found.value is not None:
                text += f"; 24 reach 80 % for {_effect_text(found, self.effects, short=True)}"
            parts.append(text)
        holds = all(self.at_detect.power(t, self.alpha) >= 0.8 for t in self.tests)
        return (
            "The paper's claim, \"a minimum of 24 participants was required to achieve 80 % "
            f'statistical power": {"reproduced" if holds else "not reproduced"} with its own '
            f"table's effects ({self.rounds_per_block} rounds per block, participant SD "
            f"{self.effects.participant_sd:g} assumed): " + "; ".join(parts) + "."
        )

    def to_markdown(self) -> str:
        lines = ["# Power analysis", "", *[f"{line}\n" for line in self.summary().split("\n")]]
        if len(self.table):
            lines += ["", self.table_markdown()]
        return "\n".join(lines)

    def table_markdown(self) -> str:
        columns = list(self.table.columns)
        header = [
            "Participants",
            *[f"{c}: {k}" for c, k in columns],
            "fits used",
            "inestimable",
            "not converged",
        ]
        lines = [
            f"Power of the opponent contrasts (Tukey p < {self.alpha}) and of the omnibus opponent "
            f"test (Wald χ², p < {self.alpha}), {self.sims} simulated "
            f"studies per size (the same studies' first participants at every size), "
            f"{self.rounds_per_block} rounds per block; in brackets the "
            "Monte-Carlo standard error (percentage points). Power is over the fits that worked: "
            "a sample whose estimates do not exist (inestimable: complete separation) or whose fit "
            f"did not converge is counted apart. Wall time {self.wall_seconds:.1f} s "
            f"({self.fits} fits, {self.fit_seconds:.1f} CPU s fitting).",
            "",
            "| " + " | ".join(header) + " |",
            "|" + "---|" * len(header),
        ]
        for n, row in self.table.iterrows():
            cells = [str(n)]
            for column, v in row.items():
                se = self.mcse.loc[n, column]
                cells.append("–" if np.isnan(v) else f"{100 * v:.0f} % ({100 * se:.1f})")
            cells += [str(self.converged[n]), str(self.inestimable[n]), str(self.not_converged[n])]
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    def plot(self, path: Path) -> None:
        """Per searched test: power against participants (the stated effects) and against the
        effect at detect_at participants, simulated points with ±1.96 MCSE and the fitted curve,
        the target and the answer with its interval."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        rows = len(self.tests)
        fig, axes = plt.subplots(rows, 2, figsize=(10, 3.6 * rows), squeeze=False)
        a, target = self.alpha, 100 * self.target_power
        base = self._base_points()
        for row, test in enumerate(self.tests):
            ax = axes[row, 0]
            here = [p for p in base if p.fits]
            x = [p.participants for p in here]
            ax.errorbar(x, [100 * p.power(test, a) for p in here],
                        yerr=[196 * p.mcse(test, a) for p in here], fmt="o", capsize=3,
                        label="simulated")  # fmt: skip
            observed = [(p.participants, p.hits(test, a), p.fits) for p in here]
            curve = Curve.fit(test, a, _size_g(test), observed)
            needed = next((s for s in self.sizes_needed if s.test == test), None)
            top = max([*x, (needed.high or needed.participants or 0) if needed else 0]) * 1.15
            grid = np.linspace(MIN_PARTICIPANTS, max(top, 10), 200)
            ax.plot(grid, 100 * curve.power(grid), color="C0", linewidth=1, label="fitted curve")
            if needed and needed.participants:
                ax.axvline(needed.participants, color="C3", linewidth=1,
                           label=f"n = {needed.participants}")  # fmt: skip
                ax.axvspan(needed.low, needed.high or grid[-1], color="C3", alpha=0.12)
            elif needed:
                ax.text(0.03, 0.9, f"{target:.0f} % not reached by {self.max_participants}",
                        transform=ax.transAxes, fontsize=8, color="C3")  # fmt: skip
            ax.axvline(self.detect_at, color="grey", linestyle=":", linewidth=1)
            ax.axhline(target, color="grey", linestyle="--", linewidth=1)
            ax.set(title=f"{_name(test)}: {self.source_short}", xlabel="participants",
                   ylabel="power (%)", ylim=(0, 100))  # fmt: skip
            ax.legend(fontsize=8, loc="lower right")
            ax = axes[row, 1]
            found = next((e for e in self.effects_detected if e.test == test), None)
            omnibus = test == OMNIBUS_TEST
            along = [p for p in self.points if p.participants == self.detect_at and p.fits
                     and _on_line(p.effects, self.effects, test)]  # fmt: skip
            if not along:
                ax.set_axis_off()
                continue
            shown = largest_contrast(self.effects) if omnibus else test
            unit = contrast_value(self.effects, shown) if omnibus else 1.0  # log-odds per x
            along.sort(key=lambda p: abs(contrast_value(p.effects, shown)))
            xs = [contrast_value(p.effects, shown) / unit for p in along]  # the search's x
            ax.errorbar(np.exp(np.multiply(xs, unit)), [100 * p.power(test, a) for p in along],
                        yerr=[196 * p.mcse(test, a) for p in along], fmt="o", capsize=3,
                        label="simulated")  # fmt: skip
            observed = [(x, p.hits(test, a), p.fits) for x, p in zip(xs, along, strict=True)]
            curve = Curve.fit(test, a, _effect_g(test), observed)
            reach = max([abs(x) for x in xs] + [abs(found.value or 0) if found else 0])
            side = math.copysign(1.0, xs[-1] if xs[-1] else 1.0)
            grid = side * np.linspace(0.0, 1.25 * reach, 200)
            ax.plot(np.exp(grid * unit), 100 * curve.power(grid), color="C0", linewidth=1,
                    label="fitted curve")  # fmt: skip
            if found and found.odds_ratio is not None:
                ax.axvline(found.odds_ratio, color="C3", linewidth=1,
                           label=f"OR {found.odds_ratio:.2f}")  # fmt: skip
                if found.odds_ratio_low is not None and found.odds_ratio_high is not None:
                    ax.axvspan(found.odds_ratio_low, found.odds_ratio_high, color="C3", alpha=0.12)
            ax.legend(fontsize=8)
            ax.axhline(target, color="grey", linestyle="--", linewidth=1)
            ax.axvline(1.0, color="grey", linewidth=0.5)
            what = f"{shown} (all differences scaled)" if omnibus else shown
            ax.set(title=f"at {self.detect_at} participants", xlabel=f"odds ratio, {what}",
                   ylim=(0, 100))  # fmt: skip
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)

    @property
    def source_short(self) -> str:
        short = self.source.split(" (")[0].split("; ")[0]
        return short + (", effects stated" if "; stated: " in self.source else "")


def _values(effects: StudyEffects) -> np.ndarray:
    """Every number of the effects, in a fixed order."""
    flat = []
    for value in asdict(effects).values():
        flat += [value[k] for k in sorted(value)] if isinstance(value, dict) else [value]
    return np.array(flat, dtype=float)


def _on_line(effects: StudyEffects, base: StudyEffects, test: str) -> bool:
    """Whether the effects are the base moved along the test's search line (to 1e-9: the search
    rounds its steps, and set_contrasts' least squares is not exact to the last bit)."""
    if test == OMNIBUS_TEST:
        shown = largest_contrast(base)
        moved = scale_effects(base, contrast_value(effects, shown) / contrast_value(base, shown))
    else:
        moved = set_contrasts(base, [(test, contrast_value(effects, test))])
    return bool(np.allclose(_values(moved), _values(effects), rtol=0, atol=1e-9))


def _name(test: str) -> str:
    return "the omnibus opponent test" if test == OMNIBUS_TEST else test


def _pct(point: Point, test: str, alpha: float) -> str:
    return f"{100 * point.power(test, alpha):.1f} % (± {100 * point.mcse(test, alpha):.1f})"


def _rate(point: Point, test: str, alpha: float) -> dict:
    return {"power": _number(point.power(test, alpha)), "mcse": _number(point.mcse(test, alpha))}


def _effect_text(e: EffectDetected, effects: StudyEffects, short: bool = False) -> str:
    if e.value is None and e.checked_value is None:
        return "none: the effects hold no opponent differences to scale"
    if e.value is None:
        return (
            f"not reached within {MAX_LOG_ODDS:g} log-odds (simulated at {e.checked_value:+.3f}"
            f"{' ×' if e.test == OMNIBUS_TEST else ''}: {100 * e.checked_power:.1f} % ± "
            f"{100 * e.checked_mcse:.1f})"
        )

    def ends(low, high, digits=2):
        return f"{'–' if low is None else f'{low:.{digits}f}'} to " + (
            "unbounded" if high is None else f"{high:.{digits}f}"
        )

    if e.test == OMNIBUS_TEST:
        text = (
            f"{e.value:.2f} × the opponent differences stated ({e.largest_contrast} then OR "
            f"{e.odds_ratio:.2f}, log-odds {math.log(e.odds_ratio):+.2f})"
        )
        if short:
            return text
        return (
            f"{text}; Monte-Carlo 95 % interval {ends(e.low, e.high)} × (OR "
            f"{ends(e.odds_ratio_low, e.odds_ratio_high)}); simulated at {e.checked_value:.3f} ×: "
            f"{100 * e.checked_power:.1f} % ± {100 * e.checked_mcse:.1f}"
        )
    stated = contrast_value(effects, e.test)
    text = (
        f"OR {e.odds_ratio:.2f} (log-odds {e.value:+.3f}; stated {stated:+.2f}, OR "
        f"{np.exp(stated):.2f})"
    )
    if short:
        return text
    return (
        f"{text}; Monte-Carlo 95 % interval OR {ends(e.odds_ratio_low, e.odds_ratio_high)}; "
        f"simulated at log-odds {e.checked_value:+.3f}: {100 * e.checked_power:.1f} % ± "
        f"{100 * e.checked_mcse:.1f}"
    )


def _number(value: float | None) -> float | None:
    return None if value is None or math.isnan(value) else float(value)


def _plain(data: dict) -> dict:
    return {k: _number(v) if isinstance(v, float) else v for k, v in data.items()}


PAPER_SOURCE = "the paper's table"


def paper_caveat(test: str = "collaboration: neg_te - pos_te", alpha: float = 0.05) -> str:
    """Why power from the paper's own estimates restates its result (with its numbers)."""
    estimate, z = PAPER_TABLE[test]
    se = estimate / z
    c = tukey_critical_value(len(OPPONENTS), 1 - alpha)
    observed = float(_power_of(test, alpha, abs(z)))
    low, high = np.exp(estimate - 1.96 * se), np.exp(estimate + 1.96 * se)
    return (
        f"these effects are the study's own estimates (tab:human-agent-glmm, "
        f"{PAPER_PARTICIPANTS} participants), so this is post-hoc ('observed') power: it restates "
        "the study's p-values rather than testing its design (Hoenig & Heisey 2001), and the one "
        f"significant contrast was picked for being large. {test}, {estimate:+.2f} log-odds with "
        f"SE {se:.3f} (from its z = {z:.2f}), has a 95 % interval of OR {low:.2f}–{high:.2f}; "
        f"its observed power at the study's own z is {100 * observed:.0f} % (Tukey critical "
        f"value {c:.3f}). Plan with the smallest effect worth detecting instead (--effect)."
    )


def pilot_caveat(results: Results, test: str) -> str:
    """The same warning for effects fitted to a pilot: its estimate's interval."""
    weights = _contrast_weights(list(results.params.index))[CONTRASTS.index(test)]
    estimate = float(weights @ results.params.to_numpy())
    se = float(np.sqrt(weights @ results.cov_params().to_numpy() @ weights))
    return (
        f"these effects are the pilot's own estimates ({results.n_groups} participants): noisy, "
        f"and power computed from them inherits that noise. {test} is {estimate:+.2f} log-odds "
        f"(SE {se:.3f}), 95 % interval OR {np.exp(estimate - 1.96 * se):.2f}–"
        f"{np.exp(estimate + 1.96 * se):.2f}: the n needed at either end differs widely. Plan "
        "with the smallest effect worth detecting (--effect)."
    )


def power_analysis(
    sizes: Sequence[int] = (),
    sims: int = 200,
    effects: StudyEffects = StudyEffects(),
    rounds_per_block: int = 100,
    alpha: float = 0.05,
    seed: int = 0,
    *,
    target_power: float = 0.8,
    detect_at: int = 24,
    tests: Sequence[str] | None = None,
    search: bool = True,
    source: str = PAPER_SOURCE,
    caveat: str | None = None,
    jobs: int = 1,
    on_fits: Callable[[int], None] | None = None,
    max_participants: int = MAX_PARTICIPANTS,
) -> PowerResult:
    """Power at ``sizes`` (the table) and, with ``search``, at ``detect_at``, the smallest n with
    ``target_power`` and the effect ``detect_at`` participants detect with it, for ``tests``
    (default: the omnibus test and the largest contrast)."""
    start = time.perf_counter()
    tests = tuple(tests) if tests else (OMNIBUS_TEST, largest_contrast(effects))
    with Simulator(sims, rounds_per_block, seed, jobs, on_fits) as sim:
        table_points = [sim.evaluate(n, effects) for n in sorted(set(sizes))]
        at_detect, needed, detected = None, [], []
        if search:
            at_detect = sim.evaluate(detect_at, effects)
            for test in tests:
                needed.append(
                    search_size(sim, test, effects, alpha, target_power, max_participants)
                )
            for test in tests:
                detected.append(search_effect(sim, test, effects, detect_at, alpha, target_power))
    columns = [_column(t) for t in TESTS]
    table = pd.DataFrame(
        [[p.power(t, alpha) for t in TESTS] for p in table_points],
        index=pd.Index([p.participants for p in table_points], name="participants"),
        columns=pd.MultiIndex.from_tuples(columns),
    )
    mcse = pd.DataFrame(
        [[p.mcse(t, alpha) for t in TESTS] for p in table_points],
        index=table.index,
        columns=table.columns,
    )
    return PowerResult(
        effects, source, caveat, sims, rounds_per_block, alpha, target_power, detect_at, tests,
        tuple(p.participants for p in table_points), table, mcse,
        {p.participants: p.fits for p in table_points},
        {p.participants: p.inestimable for p in table_points},
        {p.participants: p.not_converged for p in table_points},
        at_detect, needed, detected, list(sim.points.values()),
        time.perf_counter() - start, sim.fit_seconds, max_participants,
    )  # fmt: skip


def first_size_reaching(result: PowerResult, target: float = 0.8) -> dict[str, int | None]:
    """Smallest size of the table with power ≥ target, per test (None: none reached it)."""
    out = {}
    for column in result.table.columns:
        reached = result.table.index[result.table[column].fillna(0).to_numpy() >= target]
        out[f"{column[0]}: {column[1]}"] = int(reached[0]) if len(reached) else None
    return out
