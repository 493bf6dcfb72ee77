"""Binomial GLMMs of the rounds as lme4's ``glmer`` fits them, without R: the paper's
``success ~ opponent * condition + block_order + (1 | participant_id)`` (SPEC §5), or any lme4
formula over the round export (:mod:`analysis.formula`): random slopes, uncorrelated ``||``
terms, crossed random intercepts ``(1 | participant_id) + (1 | partner_id)``. Logit link, maximum
likelihood with the Laplace approximation (``nAGQ = 1``) or, for a single random intercept,
adaptive Gauss–Hermite quadrature.

lme4's parameters: theta, per random-effect term the lower triangle (column by column) of its
relative covariance factor T (the term's covariance is T T'), and the fixed effects beta; the
random effects are b = Lambda(theta) u with u ~ N(0, I). The Laplace deviance is
-2 log p(y | u*) + |u*|² + log det(I + A'WA), A = Z Lambda, at the conditional modes u*.

Why it is fast: the rounds collapse into binomial cells (rows alike in every column the model
reads); with one grouping factor I + A'WA is a small block per participant, so the conditional
modes (PIRLS) come from batched Newton steps, and with crossed factors it is one dense system of
a few hundred unknowns. The deviance has an exact gradient (including how the modes and the
curvature move with the parameters: one more solve), so a quasi-Newton search and a few Newton
steps reach the optimum far more precisely than lme4's derivative-free optimiser. The fixed
effects' covariance is lme4's: the beta block of the inverse of half the deviance's Hessian.
"""

from __future__ import annotations

import contextlib
import itertools
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import linalg, optimize, special, stats

from analysis.data import DataError
from analysis.design import Design, check_complete, factor_levels
from analysis.formula import DEFAULT_FORMULA, Formula, column_of, is_factor, parse

#: The grouping column of the participants (whose intercept SD the paper reports).
GROUPING = "participant_id"
# Newton steps on the conditional modes stop below this change (u is on the N(0, 1) scale).
_MODE_TOLERANCE = 1e-12
# The outer search is accepted once the largest gradient component of the deviance is below this.
_GRADIENT_TOLERANCE = 1e-6
#: lme4's isSingular(): a diagonal element of a relative covariance factor below this.
SINGULAR_TOLERANCE = 1e-4
#: What the test suite holds every fit to against lme4 on its fixtures (tests/analysis/
#: reference.py): estimates absolute, standard errors relative.
LME4_PARITY = {"estimate": 2e-5, "se": 1e-4}


def _one_blas_thread():
    """A context with BLAS held to one thread (threadpoolctl, where installed: the systems are
    small, and a thread pool's hand-overs cost more than their work)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def relatives(term: str, terms: tuple[str, ...]) -> tuple[str, ...]:
    """The other terms that contain ``term`` (car's "relatives"; marginality in Type II tests)."""
    variables = set(term.split(":"))
    return tuple(t for t in terms if t != term and variables <= set(t.split(":")))


@dataclass(frozen=True)
class RandomTerm:
    """One random-effect term of a fitted model, on the cells."""

    name: str  # lme4's group label (VarCorr): the column, ".1" added for a repeated one
    group: str  # the grouping column
    columns: tuple[str, ...]  # its model-matrix columns, lme4's names
    levels: np.ndarray  # the grouping factor's levels
    x: np.ndarray  # cells x q: the term's model matrix
    codes: np.ndarray  # each cell's level

    @property
    def q(self) -> int:
        return len(self.columns)

    @property
    def n_theta(self) -> int:
        return self.q * (self.q + 1) // 2


class _RandomEffects:
    """A = Z Lambda(theta) on the cells, stored row-wise: each cell has Q = sum of the terms' q
    entries, at ``positions`` of u, with values z @ T. With one grouping factor u is laid out
    level by level (Q per level) and the levels are independent ``segments``; otherwise term by
    term, one segment."""

    def __init__(self, terms: list[RandomTerm]):
        self.terms = terms
        self.block = len({t.group for t in terms}) == 1
        widths = [t.q for t in terms]
        self.offsets = np.r_[0, np.cumsum(widths)[:-1]].astype(int)
        self.width = Q = int(sum(widths))
        self.z = np.hstack([t.x for t in terms])
        n_cells = len(self.z)
        if self.block:
            codes = terms[0].codes
            self.size = len(terms[0].levels) * Q
            self.positions = codes[:, None] * Q + np.arange(Q)
            self.cell_segment, self.u_segment = codes, np.arange(self.size) // Q
        else:
            sizes = [len(t.levels) * t.q for t in terms]
            base = np.r_[0, np.cumsum(sizes)[:-1]]
            self.size = int(sum(sizes))
            self.positions = np.hstack(
                [
                    b + t.codes[:, None] * t.q + np.arange(t.q)
                    for b, t in zip(base, terms, strict=True)
                ]
            )
            self.cell_segment = np.zeros(n_cells, dtype=np.int64)
            self.u_segment = np.zeros(self.size, dtype=np.int64)
        self.n_segments = int(self.u_segment.max()) + 1
        # lme4's theta: per term, T's lower triangle column by column.
        rows, cols = [], []
        for offset, q in zip(self.offsets, widths, strict=True):
            for s in range(q):
                rows += [offset + r for r in range(s, q)]
                cols += [offset + s] * (q - s)
        self.theta_rows, self.theta_cols = np.array(rows), np.array(cols)
        self.diagonal = self.theta_rows == self.theta_cols
        self.n_theta = len(rows)

    def factor(self, theta: np.ndarray) -> np.ndarray:
        """The block-diagonal Q x Q matrix of every term's T."""
        t = np.zeros((self.width, self.width))
        t[self.theta_rows, self.theta_cols] = theta
        return t

    def values(self, theta: np.ndarray) -> np.ndarray:
        return self.z @ self.factor(theta)

    def times(self, values: np.ndarray, u: np.ndarray) -> np.ndarray:
        """A u."""
        return np.einsum("im,im->i", values, u[self.positions])

    def transposed_times(self, values: np.ndarray, v: np.ndarray) -> np.ndarray:
        """A' v."""
        return np.bincount(self.positions.ravel(), (values * v[:, None]).ravel(), self.size)

    def start(self) -> np.ndarray:
        """lme4's start: every T the identity."""
        return self.diagonal.astype(float)

    def normalise(self, theta: np.ndarray) -> np.ndarray:
        """T and T D (D a diagonal of signs) give the same model: make every diagonal >= 0."""
        t = self.factor(theta)
        t = t * np.where(np.diag(t) < 0, -1.0, 1.0)[None, :]
        return t[self.theta_rows, self.theta_cols]


class _Blocks:
    """I + A'WA with one grouping factor: a Q x Q block per level, inverted in one batch."""

    def __init__(self, effects: _RandomEffects):
        self.width = effects.width
        self.starts = np.flatnonzero(np.r_[True, np.diff(effects.cell_segment) != 0])
        self.identity = np.eye(effects.width)

    def update(self, values: np.ndarray, weights: np.ndarray) -> None:
        if self.width == 1:  # a random intercept: scalars (most fits; worth the shortcut)
            blocks = np.add.reduceat(weights * values[:, 0] ** 2, self.starts) + 1.0
            self.inverse = (1.0 / blocks)[:, None, None]
            self.logdet = float(np.log(blocks).sum())
            return
        outer = (weights[:, None, None] * values[:, :, None]) * values[:, None, :]
        blocks = np.add.reduceat(outer, self.starts, axis=0) + self.identity
        self.inverse = np.linalg.inv(blocks)
        self.logdet = 2.0 * float(np.log(np.linalg.cholesky(blocks).diagonal(0, 1, 2)).sum())

    def solve(self, b: np.ndarray) -> np.ndarray:
        """H^-1 b for a vector b or the columns of a matrix."""
        shaped = b.reshape(len(self.inverse), self.width, -1)
        return np.einsum("gij,gjm->gim", self.inverse, shaped).reshape(b.shape)

    def entries(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """(I + A'WA)^-1 at the pairs of u's positions (both in one level's block)."""
        return self.inverse[rows // self.width, rows % self.width, cols % self.width]


class _Dense:
    """I + A'WA with crossed grouping factors: one dense system (a few hundred unknowns)."""

    def __init__(self, effects: _RandomEffects):
        self.identity = np.eye(effects.size)
        positions = effects.positions
        self.pairs = (positions[:, :, None] * effects.size + positions[:, None, :]).reshape(
            len(positions), -1
        )

    def update(self, values: np.ndarray, weights: np.ndarray) -> None:
        outer = (weights[:, None, None] * values[:, :, None]) * values[:, None, :]
        size = len(self.identity)
        system = np.bincount(self.pairs.ravel(), outer.ravel(), size * size).reshape(size, size)
        system += self.identity
        self.cholesky = linalg.cho_factor(system, lower=True)
        self.logdet = 2.0 * float(np.log(np.diag(self.cholesky[0])).sum())
        self._inverse = None

    def solve(self, b: np.ndarray) -> np.ndarray:
        return linalg.cho_solve(self.cholesky, b)

    def entries(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        if self._inverse is None:
            self._inverse = linalg.cho_solve(self.cholesky, self.identity)
        return self._inverse[rows, cols]


@dataclass(frozen=True)
class _Cells:
    """Binomial cells: rounds alike in every column the model reads."""

    x: np.ndarray  # fixed-effects design row of each cell
    trials: np.ndarray
    successes: np.ndarray


class _Deviance:
    """The Laplace (or adaptive Gauss–Hermite) deviance of parameters (theta, beta), as lme4's
    glmer defines it, with its exact gradient."""

    def __init__(self, cells: _Cells, effects: _RandomEffects, nagq: int):
        self.cells = cells
        self.effects = effects
        self.system = _Blocks(effects) if effects.block else _Dense(effects)
        self.modes = np.zeros(effects.size)
        self.nagq = nagq
        if nagq > 1:
            nodes, weights = np.polynomial.hermite_e.hermegauss(nagq)
            self.nodes, self.log_weights = nodes, np.log(weights / np.sqrt(2 * np.pi))

    def split(self, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return params[: self.effects.n_theta], params[self.effects.n_theta :]

    def _penalised(self, eta: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Per segment: -2 log p(y | u) + |u|², lme4's penalised deviance."""
        c, e = self.cells, self.effects
        cell = -2.0 * (c.successes * eta - c.trials * np.logaddexp(0.0, eta))
        return np.bincount(e.cell_segment, cell, e.n_segments) + np.bincount(
            e.u_segment, u**2, e.n_segments
        )

    def update_modes(self, theta: np.ndarray, beta: np.ndarray):
        """Conditional modes of u (lme4's PIRLS, solved to machine precision), each level's
        Newton step halved on its own where it does not descend; returns what the gradient
        needs at the modes."""
        c, e = self.cells, self.effects
        offset = c.x @ beta
        values = e.values(theta)
        u = self.modes.copy()
        eta = offset + e.times(values, u)
        for _ in range(100):
            mu = special.expit(eta)
            self.system.update(values, c.trials * mu * (1.0 - mu))
            step = self.system.solve(u - e.transposed_times(values, c.successes - c.trials * mu))
            before = self._penalised(eta, u)
            for _ in range(30):
                trial = u - step
                eta = offset + e.times(values, trial)
                worse = self._penalised(eta, trial) > before + 1e-12
                if not worse.any():
                    break
                step = np.where(worse[e.u_segment], step / 2.0, step)
            u = trial
            if np.max(np.abs(step), initial=0.0) < _MODE_TOLERANCE:
                break
        self.modes = u
        mu = special.expit(eta)
        self.system.update(values, c.trials * mu * (1.0 - mu))
        return u, eta, mu, values

    def value_and_gradient(self, params: np.ndarray) -> tuple[float, np.ndarray]:
        """The deviance and its gradient in (theta, beta). With r = y - n mu, w = n mu (1 - mu)
        and h_i = a_i' H^-1 a_i, the log-determinant moves with W (through eta, including the
        modes' own movement, by implicit differentiation) and with A itself; the modes' part
        needs the one solve s = H^-1 A' (w' h)."""
        theta, beta = self.split(params)
        c, e = self.cells, self.effects
        u, eta, mu, values = self.update_modes(theta, beta)
        residual = c.successes - c.trials * mu
        weight = c.trials * mu * (1.0 - mu)
        # H^-1 a_i restricted to cell i's own positions, and h_i
        pairs = self.system.entries(e.positions[:, :, None], e.positions[:, None, :])
        own = np.einsum("imn,in->im", pairs, values)
        leverage = np.einsum("im,im->i", values, own)
        curvature = weight * (1.0 - 2.0 * mu) * leverage
        s = self.system.solve(e.transposed_times(values, curvature))
        moved = curvature - weight * e.times(values, s)
        g_beta = -2.0 * c.x.T @ residual + c.x.T @ moved
        # B_j = Z dLambda/dtheta_j has one entry per cell: z[:, row_j] at position col_j
        z_rows = e.z[:, e.theta_rows]
        at = e.positions[:, e.theta_cols]
        b_u = z_rows * u[at]
        g_theta = (
            (moved - 2.0 * residual) @ b_u
            + 2.0 * np.einsum("i,ij,ij->j", weight, z_rows, own[:, e.theta_cols])
            + residual @ (z_rows * s[at])
        )
        value = float(self._penalised(eta, u).sum()) + self.system.logdet
        gradient = np.r_[g_theta, g_beta]
        if self.nagq > 1:
            extra, extra_gradient = self._quadrature(theta[0], beta, u, eta, mu)
            value, gradient = value + extra, gradient + extra_gradient
        return value, gradient

    def _quadrature(self, theta, beta, u, eta, mu):
        """Adaptive Gauss–Hermite less Laplace, for one scalar random intercept: per level,
        -2 log of the quadrature sum at nodes u* + z_k / sqrt(d), d = 1 + theta² sum(w), whose
        nodes move with the mode and the curvature (their derivatives by the chain rule)."""
        c, e = self.cells, self.effects
        group = e.cell_segment
        starts = self.system.starts
        offset = eta - theta * u[group]

        def per_level(values):
            return np.add.reduceat(values, starts, axis=0)

        def score(nodes):
            """-2 log p(y | u) + u² at ``nodes`` and its partial derivatives in beta, theta, u."""
            linear = offset + theta * nodes[group]
            residual = c.successes - c.trials * special.expit(linear)
            total = per_level(residual)
            deviance = per_level(
                -2.0 * (c.successes * linear - c.trials * np.logaddexp(0.0, linear))
            )
            return (
                deviance + nodes**2,
                -2.0 * per_level(residual[:, None] * c.x),
                -2.0 * total * nodes,
                -2.0 * theta * total + 2 * nodes,
            )

        weight = c.trials * mu * (1.0 - mu)
        slope = weight * (1.0 - 2.0 * mu) * theta**2
        total_weight = per_level(weight)
        d = 1.0 + theta**2 * total_weight
        du_dbeta = -theta * per_level(weight[:, None] * c.x) / d[:, None]
        du_dtheta = (per_level(c.successes - c.trials * mu) - theta * u * total_weight) / d
        dd_dbeta = per_level(slope[:, None] * (c.x + theta * du_dbeta[group]))
        dd_dtheta = 2.0 * theta * total_weight + per_level(slope * (u + theta * du_dtheta)[group])
        at_mode, g_beta, g_theta, _ = score(u)
        scale = 1.0 / np.sqrt(d)
        ds_dbeta = -0.5 * scale[:, None] * dd_dbeta / d[:, None]
        ds_dtheta = -0.5 * scale * dd_dtheta / d
        terms, node_beta, node_theta = [], [], []
        for z, log_w in zip(self.nodes, self.log_weights, strict=True):
            node = u + z * scale
            value, k_beta, k_theta, k_u = score(node)
            terms.append(log_w - 0.5 * (value - at_mode) + 0.5 * z**2)
            node_beta.append(-0.5 * (k_beta + k_u[:, None] * (du_dbeta + z * ds_dbeta) - g_beta))
            node_theta.append(-0.5 * (k_theta + k_u * (du_dtheta + z * ds_dtheta) - g_theta))
        terms = np.column_stack(terms)
        log_total = special.logsumexp(terms, axis=1)
        share = np.exp(terms - log_total[:, None])  # each node's part of the integral
        grad_beta = -2.0 * np.einsum("gk,kgp->p", share, np.array(node_beta))
        grad_theta = -2.0 * np.einsum("gk,kg->", share, np.array(node_theta))
        return float(-2.0 * log_total.sum()), np.r_[grad_theta, grad_beta]

    def value(self, params: np.ndarray) -> float:
        return self.value_and_gradient(params)[0]


@dataclass
class _Optimum:
    params: np.ndarray  # (theta, beta)
    deviance: float
    gradient: np.ndarray
    hessian: np.ndarray
    boundary: np.ndarray  # theta (and beta: never) held at lme4's bound 0
    converged: bool
    message: str


def without_blank_groups(rounds: pd.DataFrame, spec: Formula) -> tuple[pd.DataFrame, dict]:
    """The rounds without those whose grouping factor is blank (a round against an agent has
    no ``partner_id``), as lme4's ``na.action = na.omit`` leaves them out; and how many were
    left out for each grouping factor blank in them. A blank anywhere else is still refused
    (:func:`analysis.design.check_complete`): the export never leaves one."""
    blank = np.zeros(len(rounds), dtype=bool)
    dropped = {}
    for group in dict.fromkeys(term.group for term in spec.random):
        if group not in rounds.columns:
            continue  # check_complete names the missing column
        missing = rounds[group].isna().to_numpy()
        if missing.any():
            dropped[group] = int(missing.sum())
            blank |= missing
    if not blank.any():
        return rounds, {}
    if blank.all():
        names = " and ".join(dropped)
        raise DataError(
            f"every one of the {len(rounds)} rounds has a blank {names}: the model has no rounds "
            "to fit (rounds against an agent have no partner_id)"
        )
    return rounds.loc[~blank].reset_index(drop=True), dropped


class Model:
    """A GLMM of a validated round-level frame (see :func:`analysis.data.load_rounds`).

    ``formula``: lme4's syntax (a string, or a parsed :class:`analysis.formula.Formula`). Data
    the model cannot be estimated from raise :class:`DataError`, naming why.
    """

    def __init__(self, rounds: pd.DataFrame, formula: str | Formula = DEFAULT_FORMULA):
        self.formula_spec = parse(formula) if isinstance(formula, str) else formula
        spec = self.formula_spec
        rounds, self.dropped = without_blank_groups(rounds, spec)
        self.rounds = rounds
        check_complete(rounds, spec.columns)
        self.design = Design.learn(spec.fixed, rounds)
        self.terms = spec.fixed.labels
        self.exog_names = list(self.design.names)
        self.assign = list(self.design.assign)
        self.opponents = self.design.levels.get("opponent", ())
        self.n_obs = len(rounds)
        cell = rounds.groupby(list(spec.columns[1:]), sort=False, observed=True).ngroup()
        cell = cell.to_numpy()
        order = self._cell_order(cell)
        n_cells = int(cell.max()) + 1
        first = np.full(n_cells, len(cell), dtype=np.int64)
        np.minimum.at(first, cell, np.arange(len(cell)))
        first = first[order]
        frame = rounds.iloc[first]
        remap = np.empty(n_cells, dtype=np.int64)
        remap[order] = np.arange(n_cells)
        key = remap[cell]
        success = rounds["success"].to_numpy(dtype=float)
        self._cells = _Cells(
            x=self.design.matrix(frame),
            trials=np.bincount(key, minlength=n_cells).astype(float),
            successes=np.bincount(key, weights=success, minlength=n_cells),
        )
        self.random_terms = self._random_terms(frame)
        self._effects = _RandomEffects(self.random_terms)
        participants = [t for t in self.random_terms if t.group == GROUPING]
        self.participants = (
            participants[0].levels
            if participants
            else np.asarray(factor_levels(rounds[GROUPING].astype(str)))
        )
        self._check_estimable()

    def _cell_order(self, cell: np.ndarray) -> np.ndarray:
        """Cells sorted by the level of the grouping factor when there is one (a level's cells
        then sit together, for the per-level blocks)."""
        groups = {t.group for t in self.formula_spec.random}
        n_cells = int(cell.max()) + 1
        if len(groups) != 1:
            return np.arange(n_cells)
        codes = pd.Categorical(self.rounds[groups.pop()].astype(str)).codes
        per_cell = np.zeros(n_cells, dtype=np.int64)
        per_cell[cell] = codes
        return np.argsort(per_cell, kind="stable")

    def _random_terms(self, frame: pd.DataFrame) -> list[RandomTerm]:
        """lme4's terms, in lme4's order: by decreasing number of levels (mkReTrms reverses the
        ascending order when any term has more levels than the one before it)."""
        terms = []
        for term in self.formula_spec.random:
            design = Design.learn(term.terms, self.rounds)
            levels = pd.Categorical(self.rounds[term.group].astype(str)).categories
            codes = pd.Categorical(frame[term.group].astype(str), categories=levels).codes
            terms.append((term.group, design, np.asarray(levels), codes.astype(np.int64)))
        sizes = [len(t[2]) for t in terms]
        if any(b > a for a, b in itertools.pairwise(sizes)):
            terms = [terms[i] for i in np.argsort(sizes, kind="stable")[::-1]]
        seen: dict[str, int] = {}
        result = []
        for group, design, levels, codes in terms:
            count = seen.get(group, 0)
            seen[group] = count + 1
            name = group if count == 0 else f"{group}.{count}"
            result.append(
                RandomTerm(name, group, design.names, levels, design.matrix(frame), codes)
            )
        return result

    def _check_estimable(self) -> None:
        """Refuse data whose maximum likelihood estimate does not exist, saying why."""
        for term in self.random_terms:
            if len(term.levels) < 2:
                raise DataError(
                    f"the rounds hold one {term.group} only; a random effect needs several"
                )
        x = self._cells.x
        if np.linalg.matrix_rank(x) < x.shape[1]:
            raise DataError(
                "the fixed-effects design is rank deficient: some of its columns are confounded "
                "in these rounds (for example block order constant, or a level combination never "
                "played); lme4 would drop columns, this model cannot be estimated as written"
            )
        for term in self.formula_spec.fixed.terms:
            if all(is_factor(v) for v in term.variables):
                self._check_separation(term.variables)
        if self._effects.size >= self.n_obs:
            raise DataError(
                f"the model has {self._effects.size} random effects for {self.n_obs} rounds: "
                "too many to estimate (lme4 refuses this too)"
            )

    def _check_separation(self, variables: tuple[str, ...]) -> None:
        columns = [column_of(v) for v in variables]
        cells = self.rounds.groupby(columns, observed=True)["success"].agg(["sum", "count"])
        for index, (successes, trials) in cells.iterrows():
            if successes in (0, trials):
                outcome = "successes" if successes else "failures"
                where = ", ".join(
                    f"{v} {level}" for v, level in zip(variables, np.atleast_1d(index), strict=True)
                )
                raise DataError(
                    f"every round with {where} is one of the {outcome}: complete separation, "
                    "the model cannot converge (its estimates run off to infinity)"
                )

    @property
    def formula(self) -> str:
        return self.formula_spec.text()

    def fit(self, nagq: int = 1) -> Results:
        """Maximum likelihood; ``nagq`` > 1 uses that many adaptive Gauss–Hermite points (lme4
        allows it for one scalar random effect only, and so does this)."""
        if nagq < 1:
            raise ValueError("nagq must be at least 1")
        if nagq > 1 and (len(self.random_terms) != 1 or self.random_terms[0].q != 1):
            raise DataError(
                "adaptive quadrature (nAGQ > 1) needs a single random intercept, as in lme4; "
                "this model has other random effects: fit it with the Laplace approximation"
            )
        deviance = _Deviance(self._cells, self._effects, nagq)
        # The systems are small: a BLAS thread pool's hand-overs cost more than their work (on a
        # busy 2-core machine a crossed fit took 1.06 s with it, 0.18 s without).
        with _one_blas_thread():
            optimum = _minimise_deviance(deviance, self._start())
            if optimum.boundary.any():
                # The deviance is even in each diagonal of T, so 0 is a stationary point of it
                # whatever the data: a fit ending there is searched again from off the bound, in
                # case it stopped on a saddle (as lme4's derivative-free optimiser cannot).
                nudged = optimum.params.copy()
                nudged[optimum.boundary] = 0.1
                other = _minimise_deviance(deviance, nudged)
                if other.deviance < optimum.deviance - 1e-9:
                    optimum = other
        return Results(self, optimum, nagq, deviance)

    def _start(self) -> np.ndarray:
        """Ordinary logistic regression for beta and every T the identity, like lme4's start."""
        c = self._cells
        beta = np.zeros(c.x.shape[1])
        for _ in range(50):
            mu = special.expit(c.x @ beta)
            weight = c.trials * mu * (1 - mu)
            try:
                step = np.linalg.solve(
                    c.x.T @ (weight[:, None] * c.x), c.x.T @ (c.successes - c.trials * mu)
                )
            except np.linalg.LinAlgError:  # separated data: the weights vanish; start here
                break
            beta += step
            # Separated data send the estimates off to infinity; the fit will say so.
            if np.max(np.abs(step)) < 1e-10 or np.max(np.abs(beta)) > 30:
                break
        return np.r_[self._effects.start(), beta]


def _minimise_deviance(deviance: _Deviance, start: np.ndarray) -> _Optimum:
    """Quasi-Newton to the neighbourhood of the optimum, then Newton steps to polish it.

    The deviance depends on each T only through T T', so the search runs unconstrained and
    then makes T's diagonal non-negative (flipping columns); a diagonal that vanishes is put on
    lme4's bound 0 if that is no worse (a boundary, "singular", fit).
    """
    effects = deviance.effects
    objective = deviance.value_and_gradient

    def normalised(params):
        params = params.copy()
        params[: effects.n_theta] = effects.normalise(params[: effects.n_theta])
        return params

    search = optimize.minimize(
        objective, start, jac=True, method="BFGS", options={"maxiter": 2000, "gtol": 1e-8}
    )
    params = normalised(search.x)
    value, gradient = objective(params)
    hessian = _hessian(objective, params)
    for _ in range(20):
        if np.max(np.abs(gradient)) < 1e-9:
            break
        try:
            step = np.linalg.solve(hessian, gradient)
        except np.linalg.LinAlgError:
            break
        trial = normalised(params - step)
        trial_value, trial_gradient = objective(trial)
        if not trial_value <= value + 1e-9:
            break
        params, value, gradient = trial, trial_value, trial_gradient
        hessian = _hessian(objective, params)
    diagonal = np.flatnonzero(effects.diagonal)
    vanishing = diagonal[params[diagonal] < 1e-6]
    if len(vanishing):  # snap vanishing diagonals onto the boundary if that is no worse
        at_zero = params.copy()
        at_zero[vanishing] = 0.0
        zero_value, zero_gradient = objective(at_zero)
        if zero_value <= value + 1e-9:
            params, value, gradient = at_zero, zero_value, zero_gradient
            hessian = _hessian(objective, params)
    boundary = np.zeros(len(params), dtype=bool)
    boundary[diagonal] = params[diagonal] == 0.0
    finite = bool(np.all(np.isfinite(params)) and np.isfinite(value))
    # On the boundary only the other parameters' curvature must be positive.
    inside = ~_held(effects, boundary)
    positive = finite and bool(np.all(np.linalg.eigvalsh(hessian[np.ix_(inside, inside)]) > 0))
    small_gradient = finite and np.max(np.abs(gradient[inside])) < _GRADIENT_TOLERANCE * max(
        1.0, value / 1e4
    )
    converged = bool(small_gradient and positive)
    if not finite:
        message = "the estimates diverged (quasi-complete separation?)"
    elif not small_gradient:
        message = f"the largest gradient component is {np.max(np.abs(gradient)):.2g}"
    elif not positive:
        message = "the Hessian is not positive definite"
    else:
        message = "converged"
    return _Optimum(params, value, gradient, hessian, boundary, converged, message)


def _held(effects: _RandomEffects, boundary: np.ndarray) -> np.ndarray:
    """The parameters a boundary fit holds: every theta of a column of T whose diagonal is 0
    (with T_ss = 0, the column's lower entries trade off against the next column's: no
    curvature)."""
    held = np.zeros(len(boundary), dtype=bool)
    for index in np.flatnonzero(boundary[: effects.n_theta]):
        held[: effects.n_theta] |= effects.theta_cols == effects.theta_cols[index]
    return held


def _hessian(objective, params: np.ndarray, h: float = 1e-5) -> np.ndarray:
    """Central differences of the exact gradient (valid on the boundary too: the deviance is
    defined for any sign of T); symmetrised."""
    n = len(params)
    hessian = np.empty((n, n))
    for i in range(n):
        up, down = params.copy(), params.copy()
        step = h * max(1.0, abs(params[i]))
        up[i] += step
        down[i] -= step
        hessian[i] = (objective(up)[1] - objective(down)[1]) / (2 * step)
    return (hessian + hessian.T) / 2


class Results:
    """A fitted GLMM: estimates, their covariance, and lme4-style summaries."""

    def __init__(self, model: Model, optimum: _Optimum, nagq: int, deviance: _Deviance):
        self.model = model
        self.nagq = nagq
        self._deviance = deviance
        self._optimum = optimum
        n_theta = model._effects.n_theta
        self.theta = optimum.params[:n_theta]
        self.params = pd.Series(optimum.params[n_theta:], index=model.exog_names, name="estimate")
        self.deviance = optimum.deviance
        self.llf = -optimum.deviance / 2.0
        self.converged = optimum.converged
        self.singular = bool(np.any(self.theta[model._effects.diagonal] < SINGULAR_TOLERANCE))
        self.convergence_message = optimum.message + (
            " (boundary (singular) fit: a random-effect variance or correlation is on the edge "
            "of its range)"
            if self.singular
            else ""
        )
        self.gradient = optimum.gradient
        self.n_obs = model.n_obs
        self.n_groups = len(model.participants)
        self._cov = self._fixed_effect_covariance()

    def _fixed_effect_covariance(self) -> pd.DataFrame:
        """lme4's ``vcov`` for glmer: the beta block of the inverse of half the Hessian of the
        deviance in (theta, beta). At a boundary fit the parameters it holds (see ``_held``)
        are left out when the whole Hessian is not positive definite; as in lme4, a block that
        is not positive definite either falls back to the covariance given theta ("RX")."""
        hessian, p = self._optimum.hessian, len(self.params)
        held = _held(self.model._effects, self._optimum.boundary)
        cov = None
        for keep in (np.ones(len(hessian), dtype=bool), ~held):
            part = hessian[np.ix_(keep, keep)]
            if np.all(np.isfinite(part)) and np.all(np.linalg.eigvalsh(part) > 0):
                cov = np.linalg.inv(part / 2.0)[-p:, -p:]
                break
        if cov is None:
            for candidate in (self._inverse_block, self._conditional_covariance):
                cov = candidate()
                if np.all(np.isfinite(cov)) and np.all(np.linalg.eigvalsh(cov) > 0):
                    break
            else:
                cov = np.full((p, p), np.nan)
        names = list(self.params.index)
        return pd.DataFrame((cov + cov.T) / 2.0, index=names, columns=names)

    def _inverse_block(self) -> np.ndarray:
        """lme4's first choice whatever the Hessian: the beta block of its inverse."""
        p = len(self.params)
        try:
            return np.linalg.inv(self._optimum.hessian / 2.0)[-p:, -p:]
        except np.linalg.LinAlgError:
            return np.full((p, p), np.nan)

    def _conditional_covariance(self) -> np.ndarray:
        """The fixed effects' covariance given theta (lme4's from RX): the inverse of
        X'WX - X'WA H^-1 A'WX at the modes."""
        deviance = _Deviance(self.model._cells, self.model._effects, 1)
        _, _, mu, values = deviance.update_modes(self.theta, self.params.to_numpy())
        x = self.model._cells.x
        weighted = (self.model._cells.trials * mu * (1 - mu))[:, None] * x
        effects = self.model._effects
        awx = np.column_stack([effects.transposed_times(values, c) for c in weighted.T])
        schur = x.T @ weighted - awx.T @ deviance.system.solve(awx)
        try:
            with np.errstate(all="ignore"):
                return np.linalg.inv(schur)
        except np.linalg.LinAlgError:
            return np.full(schur.shape, np.nan)

    @property
    def messages(self) -> list[str]:
        """What lme4 would say of this fit, in its words: "boundary (singular) fit: see
        help('isSingular')" for a singular fit, and a failure to converge (with this fit's own
        reason: its criteria are tighter than lme4's gradient check)."""
        out = [] if self.converged else [f"Model failed to converge: {self._optimum.message}"]
        return out + (["boundary (singular) fit: see help('isSingular')"] if self.singular else [])

    def cov_params(self) -> pd.DataFrame:
        return self._cov

    @property
    def bse(self) -> pd.Series:
        return pd.Series(np.sqrt(np.diag(self._cov)), index=self.params.index, name="se")

    @property
    def tvalues(self) -> pd.Series:
        return (self.params / self.bse).rename("z")

    @property
    def pvalues(self) -> pd.Series:
        return pd.Series(2.0 * stats.norm.sf(np.abs(self.tvalues)), index=self.params.index)

    @property
    def n_params(self) -> int:
        """lme4's df of logLik: fixed effects and theta."""
        return len(self.params) + len(self.theta)

    @property
    def aic(self) -> float:
        return self.deviance + 2.0 * self.n_params

    @property
    def bic(self) -> float:
        return self.deviance + np.log(self.n_obs) * self.n_params

    def covariances(self) -> list[np.ndarray]:
        """Each random-effect term's covariance matrix T T' (log-odds scale)."""
        t = self.model._effects.factor(self.theta)
        out = []
        for term, offset in zip(self.model.random_terms, self.model._effects.offsets, strict=True):
            block = t[offset : offset + term.q, offset : offset + term.q]
            out.append(block @ block.T)
        return out

    def var_corr(self) -> pd.DataFrame:
        """lme4's ``as.data.frame(VarCorr(m))``: a row per variance (var2 empty) and per
        covariance, with ``vcov`` and ``sdcor`` (SD, or correlation; NaN beside an SD of 0)."""
        rows = []
        for term, cov in zip(self.model.random_terms, self.covariances(), strict=True):
            sd = np.sqrt(np.diag(cov))
            for i, name in enumerate(term.columns):
                rows.append((term.name, name, None, cov[i, i], sd[i]))
            for j in range(term.q):
                for i in range(j + 1, term.q):
                    with np.errstate(invalid="ignore", divide="ignore"):
                        corr = cov[i, j] / (sd[i] * sd[j])
                    rows.append((term.name, term.columns[j], term.columns[i], cov[i, j], corr))
        return pd.DataFrame(rows, columns=["grp", "var1", "var2", "vcov", "sdcor"])

    @property
    def sd_participant(self) -> float:
        """The SD of the participants' random intercept (the paper's), NaN if the model has
        none."""
        for term, cov in zip(self.model.random_terms, self.covariances(), strict=True):
            if term.group == GROUPING and term.columns[0] == "(Intercept)":
                return float(np.sqrt(cov[0, 0]))
        return float("nan")

    def icc(self) -> dict[str, float]:
        """Latent-scale intraclass correlation per grouping factor, sigma²_k / (sum of the
        intercept variances + pi²/3); only for a model of random intercepts (with slopes it
        depends on the covariates)."""
        if any(t.columns != ("(Intercept)",) for t in self.model.random_terms):
            return {}
        variances = {
            t.name: float(c[0, 0])
            for t, c in zip(self.model.random_terms, self.covariances(), strict=True)
        }
        total = sum(variances.values()) + np.pi**2 / 3
        return {name: v / total for name, v in variances.items()}

    def _profiler(self, index: int):
        """The profiled deviance of term ``index``'s first SD (its T[0, 0]): a function of the
        SD returning the deviance minimised over every other parameter and its gradient in the
        SD there, each search starting where the last one ended (``state["params"]``)."""
        effects = self.model._effects
        at = int(np.flatnonzero(effects.theta_cols == effects.offsets[index])[0])
        free = np.arange(len(self._optimum.params)) != at
        others = np.flatnonzero(effects.diagonal)
        others = others[others != at]
        state = {"params": self._optimum.params.copy()}
        deviance = _Deviance(self.model._cells, effects, self.nagq)

        def profiled(sd: float) -> tuple[float, float]:
            """Another term's SD at 0 is moved off it first: the deviance is even in it, so its
            gradient there is 0 and a quasi-Newton search would stay on that saddle where the
            profile leaves the bound."""
            params = state["params"].copy()
            bound = others[np.abs(params[others]) < 1e-3]
            params[bound] = 0.05

            def objective(rest):
                params[free], params[at] = rest, sd
                value, gradient = deviance.value_and_gradient(params)
                return value, gradient[free]

            rest = optimize.minimize(
                objective, params[free], jac=True, method="BFGS", options={"gtol": 1e-7}
            ).x
            params[free], params[at] = rest, sd
            value, gradient = deviance.value_and_gradient(params)
            state["params"] = params
            return value, gradient[at]

        return profiled, state, at

    def profile_rise(self, index: int, sd: float) -> float:
        """How far the profiled deviance of term ``index``'s first SD rises above the optimum's at
        ``sd`` (a profile interval's ends are where it reaches the chi-square quantile)."""
        profiled, _, _ = self._profiler(index)
        return profiled(sd)[0] - self.deviance

    def profile_interval(self, index: int, level: float = 0.95) -> tuple[float, float]:
        """The profile-likelihood interval of the SD of term ``index``'s first column (its
        T[0, 0]), as lme4's ``confint(method = "profile")``: where the deviance, minimised over
        every other parameter, rises by the chi-square quantile. lme4 interpolates a spline
        through its profile; the ends here are solved for (Newton on the signed root of the
        rise, whose slope is the deviance's gradient at the profiled optimum, kept in a
        bracket), with 0 as the lower end where the rise at 0 is below the quantile."""
        profiled, state, at = self._profiler(index)
        target = np.sqrt(stats.chi2.ppf(level, 1))
        best = self._optimum.params.copy()

        def rise(sd: float) -> tuple[float, float]:
            """sqrt(deviance rise) - target at ``sd``, and its slope."""
            value, slope = profiled(sd)
            root = np.sqrt(max(value - self.deviance, 1e-300))
            return root - target, slope / (2.0 * root)

        def solve(low: float, high: float, guess: float) -> float:
            """The root of ``rise`` in [low, high] (it changes sign there)."""
            sd = guess
            for _ in range(60):
                value, slope = rise(sd)
                if abs(value) < 1e-9:
                    return sd
                if (value < 0) == (sd > self.theta[at]):  # below the quantile: move outwards
                    low = sd
                else:
                    high = sd
                step = sd - value / slope if slope else np.nan
                sd = step if low < step < high else (low + high) / 2
                if high - low < 1e-10:
                    return sd
            return sd

        sd = float(self.theta[at])
        try:
            se = float(np.sqrt(2.0 * np.linalg.inv(self._optimum.hessian)[at, at]))
        except np.linalg.LinAlgError:
            se = np.nan
        if not np.isfinite(se) or se <= 0:
            se = max(sd, 0.1) / 2
        high = sd + 2 * target * se
        state["params"] = best
        while rise(high)[0] < 0:  # widen until the rise passes the quantile
            high *= 2
        state["params"] = best
        upper = solve(sd, high, min(sd + target * se, (sd + high) / 2))
        state["params"] = best
        if sd == 0.0 or rise(0.0)[0] <= 0:
            return 0.0, upper
        state["params"] = best
        lower = solve(0.0, sd, max(sd - target * se, sd / 2))
        return lower, upper

    def profile_intervals(self, level: float = 0.95) -> pd.DataFrame:
        """:meth:`profile_interval` of every random-effect term's first SD."""
        rows = []
        for index, (term, cov) in enumerate(
            zip(self.model.random_terms, self.covariances(), strict=True)
        ):
            low, high = self.profile_interval(index, level)
            rows.append((term.name, term.columns[0], float(np.sqrt(cov[0, 0])), low, high))
        return pd.DataFrame(rows, columns=["grp", "var1", "sd", "low", "high"])

    @property
    def random_effects(self) -> pd.Series:
        """Conditional modes of each participant's intercept (lme4's ``ranef``)."""
        deviance = _Deviance(self.model._cells, self.model._effects, 1)
        u = deviance.update_modes(self.theta, self.params.to_numpy())[0]
        effects = self.model._effects
        b = (u.reshape(-1, effects.width) @ effects.factor(self.theta).T) if effects.block else None
        for index, term in enumerate(self.model.random_terms):
            if term.group == GROUPING and term.columns[0] == "(Intercept)":
                if b is not None:
                    return pd.Series(b[:, effects.offsets[index]], index=term.levels)
                t = effects.factor(self.theta)[effects.offsets[index], effects.offsets[index]]
                start = sum(len(r.levels) * r.q for r in self.model.random_terms[:index])
                first = start + np.arange(len(term.levels)) * term.q
                return pd.Series(t * u[first], index=term.levels)
        return pd.Series(dtype=float)

    def fixef_table(self) -> pd.DataFrame:
        return pd.DataFrame(
            {"estimate": self.params, "se": self.bse, "z": self.tvalues, "p": self.pvalues}
        )

    def summary(self) -> str:
        """Text laid out like R's ``summary(glmer(...))``."""
        method = (
            "Laplace Approximation"
            if self.nagq == 1
            else f"Adaptive Gauss-Hermite Quadrature, nAGQ = {self.nagq}"
        )
        table = self.fixef_table()
        width = max(len(name) for name in table.index)
        lines = [
            f"Generalized linear mixed model fit by maximum likelihood ({method})",
            " Family: binomial  ( logit )",
            f"Formula: {self.model.formula}",
            "",
            f"{'AIC':>10}{'BIC':>10}{'logLik':>10}{'deviance':>10}",
            f"{self.aic:10.1f}{self.bic:10.1f}{self.llf:10.1f}{self.deviance:10.1f}",
            "",
            "Random effects:",
            *self._random_effects_lines(),
            f"Number of obs: {self.n_obs}, groups:  "
            + "; ".join(
                f"{g}, {n}"
                for g, n in dict.fromkeys((t.group, len(t.levels)) for t in self.model.random_terms)
            ),
            "",
            "Fixed effects:",
            f"{'':<{width}} {'Estimate':>10} {'Std. Error':>10} {'z value':>8} {'Pr(>|z|)':>10}",
        ]
        for name, row in table.iterrows():
            lines.append(
                f"{name:<{width}} {row.estimate:10.5f} {row.se:10.5f} {row.z:8.3f} "
                f"{_format_p(row.p):>10}"
            )
        lines += ["", f"Convergence: {self.convergence_message}", *self.messages]
        return "\n".join(lines)

    def _random_effects_lines(self) -> list[str]:
        rows = []
        for term, cov in zip(self.model.random_terms, self.covariances(), strict=True):
            sd = np.sqrt(np.diag(cov))
            for i, name in enumerate(term.columns):
                with np.errstate(invalid="ignore", divide="ignore"):
                    corr = [cov[i, j] / (sd[i] * sd[j]) for j in range(i)]
                shown = " ".join("  NaN" if not np.isfinite(c) else f"{c:5.2f}" for c in corr)
                rows.append((term.name if i == 0 else "", name, cov[i, i], sd[i], shown))
        group_width = max(len("Groups"), *(len(r[0]) for r in rows))
        name_width = max(len("Name"), *(len(r[1]) for r in rows))
        corr = any(r[4] for r in rows)
        lines = [
            f" {'Groups':<{group_width}} {'Name':<{name_width}} {'Variance':>9} {'Std.Dev.':>9}"
            + (" Corr" if corr else "")
        ]
        for group, name, variance, sd, shown in rows:
            lines.append(
                f" {group:<{group_width}} {name:<{name_width}} {variance:9.4f} {sd:9.4f}"
                + (f" {shown}" if shown else "")
            )
        return lines


def _format_p(p: float) -> str:
    return "<2e-16" if p < 2e-16 else f"{p:.3g}"
