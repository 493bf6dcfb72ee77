"""The paper's binomial GLMM, fitted as lme4's ``glmer`` fits it, without R.

``success ~ opponent * condition + block_order + (1 | participant_id)``, logit link, maximum
likelihood with the Laplace approximation (``nAGQ = 1``) or adaptive Gauss–Hermite quadrature.

Why it is fast: every participant's rounds collapse into a handful of binomial cells (one per
opponent x condition x block order), the random intercept is scalar, so the conditional modes come
from a vectorised 1-D Newton iteration; the deviance (Laplace or quadrature) has an exact gradient
(including how the modes move with the parameters), so a quasi-Newton search and a few Newton
steps reach the optimum far more precisely than lme4's derivative-free optimiser. The fixed
effects' covariance is lme4's: the beta block of the inverse of half the deviance's Hessian.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import optimize, special, stats

from analysis.data import CONDITIONS, OPPONENTS, DataError

FULL_TERMS = ("opponent", "condition", "block_order", "opponent:condition")
FORMULA_RESPONSE = "success"
GROUPING = "participant_id"
# Newton steps on the conditional modes stop below this change (u is on the N(0, 1) scale).
_MODE_TOLERANCE = 1e-12
# The outer search is accepted once the largest gradient component of the deviance is below this.
_GRADIENT_TOLERANCE = 1e-6


def formula(terms: tuple[str, ...]) -> str:
    """The R formula of a model with these fixed-effect terms."""
    shown = list(terms)
    if "opponent:condition" in shown and {"opponent", "condition"} <= set(shown):
        shown = [t for t in shown if t not in ("condition", "opponent:condition")]
        shown[shown.index("opponent")] = "opponent * condition"
    fixed = " + ".join(shown) if shown else "1"
    return f"{FORMULA_RESPONSE} ~ {fixed} + (1 | {GROUPING})"


def relatives(term: str, terms: tuple[str, ...]) -> tuple[str, ...]:
    """The other terms that contain ``term`` (car's "relatives"; marginality in Type II tests)."""
    variables = set(term.split(":"))
    return tuple(t for t in terms if t != term and variables <= set(t.split(":")))


def design_matrix(
    frame: pd.DataFrame, terms: tuple[str, ...], opponents: tuple[str, ...]
) -> tuple[np.ndarray, list[str], list[int]]:
    """R's treatment-contrast model matrix: columns, their names and the term each belongs to.

    ``assign`` follows R: 0 for the intercept, i for the i-th term.
    """
    columns = [np.ones(len(frame))]
    names = ["(Intercept)"]
    assign = [0]
    opponent_dummies = {
        f"opponent{level}": (frame["opponent"].to_numpy() == level).astype(float)
        for level in opponents[1:]
    }
    competition = {
        f"condition{CONDITIONS[1]}": (frame["condition"].to_numpy() == CONDITIONS[1]).astype(float)
    }
    blocks = {"block_order": frame["block_order"].to_numpy(dtype=float)}
    for index, term in enumerate(terms, start=1):
        if term == "opponent":
            parts = opponent_dummies
        elif term == "condition":
            parts = competition
        elif term == "block_order":
            parts = blocks
        elif term == "opponent:condition":
            parts = {
                f"{a}:{b}": x * y
                for a, x in opponent_dummies.items()
                for b, y in competition.items()
            }
        else:
            raise ValueError(f"unknown model term {term!r}")
        for name, column in parts.items():
            columns.append(column)
            names.append(name)
            assign.append(index)
    return np.column_stack(columns), names, assign


@dataclass(frozen=True)
class _Cells:
    """Binomial cells: rows with the same participant and design row, sorted by participant."""

    x: np.ndarray  # design row of each cell
    trials: np.ndarray
    successes: np.ndarray
    group: np.ndarray  # participant index of each cell
    starts: np.ndarray  # first cell of each participant (for np.add.reduceat)


def _cells(x: np.ndarray, pattern: np.ndarray, group: np.ndarray, success: np.ndarray) -> _Cells:
    """Collapse rounds by participant and covariate pattern (counting sort: no row sorting)."""
    n_patterns = int(pattern.max()) + 1
    key = group.astype(np.int64) * n_patterns + pattern
    size = (int(group.max()) + 1) * n_patterns
    trials = np.bincount(key, minlength=size)
    keys = np.flatnonzero(trials)
    first = np.full(size, len(key), dtype=np.int64)
    np.minimum.at(first, key, np.arange(len(key)))
    cell_group = keys // n_patterns
    return _Cells(
        x=x[first[keys]],
        trials=trials[keys].astype(float),
        successes=np.bincount(key, weights=success, minlength=size)[keys],
        group=cell_group,
        starts=np.flatnonzero(np.r_[True, cell_group[1:] != cell_group[:-1]]),
    )


class _Deviance:
    """Laplace / adaptive Gauss–Hermite deviance of the model, as lme4 defines it."""

    def __init__(self, cells: _Cells, n_groups: int, nagq: int, quadrature: bool | None = None):
        """``quadrature`` runs the adaptive Gauss–Hermite code; by default only for ``nagq`` > 1,
        since one node is the Laplace approximation (the tests run that one node through it)."""
        self.cells = cells
        self.n_groups = n_groups
        self.modes = np.zeros(n_groups)
        self.nagq = nagq
        self.quadrature = nagq > 1 if quadrature is None else quadrature
        if self.quadrature:
            nodes, weights = np.polynomial.hermite_e.hermegauss(nagq)
            self.nodes, self.log_weights = nodes, np.log(weights / np.sqrt(2 * np.pi))

    def _sum(self, values: np.ndarray) -> np.ndarray:
        return np.add.reduceat(values, self.cells.starts, axis=0)

    def _conditional_loglik(self, offset: np.ndarray, theta: float, u: np.ndarray) -> np.ndarray:
        """Per participant: -2 log p(y | u) + u², lme4's penalised deviance."""
        c = self.cells
        eta = offset + theta * u[c.group]
        return self._sum(-2.0 * (c.successes * eta - c.trials * np.logaddexp(0.0, eta))) + u**2

    def update_modes(self, beta: np.ndarray, theta: float) -> np.ndarray:
        """Conditional modes of the spherical random effects (lme4's PIRLS, solved exactly)."""
        c = self.cells
        offset = c.x @ beta
        u = self.modes.copy()
        if theta == 0.0:
            self.modes = np.zeros_like(u)
            return self.modes
        for _ in range(100):
            mu = special.expit(offset + theta * u[c.group])
            gradient = -theta * self._sum(c.successes - c.trials * mu) + u
            curvature = theta**2 * self._sum(c.trials * mu * (1.0 - mu)) + 1.0
            step = gradient / curvature
            before = self._conditional_loglik(offset, theta, u)
            # Halve steps that do not descend (rare: the objective is convex in u).
            for _ in range(30):
                trial = u - step
                worse = self._conditional_loglik(offset, theta, trial) > before + 1e-12
                if not worse.any():
                    break
                step = np.where(worse, step / 2.0, step)
            u = trial
            if np.max(np.abs(step)) < _MODE_TOLERANCE:
                break
        self.modes = u
        return u

    def _score(self, offset: np.ndarray, theta: float, u: np.ndarray):
        """At random effects ``u``: per participant, the partial derivatives of the penalised
        deviance with respect to beta, theta and u (the modes held fixed)."""
        c = self.cells
        residual = c.successes - c.trials * special.expit(offset + theta * u[c.group])
        total = self._sum(residual)
        return (
            -2.0 * self._sum(residual[:, None] * c.x),
            -2.0 * total * u,
            -2.0 * theta * total + 2 * u,
        )

    def value_and_gradient(self, params: np.ndarray) -> tuple[float, np.ndarray]:
        """The deviance and its exact gradient in (beta, theta), counting how the conditional
        modes and their curvature move with the parameters (implicit differentiation)."""
        beta, theta = params[:-1], params[-1]
        c = self.cells
        offset = c.x @ beta
        u = self.update_modes(beta, theta)
        mu = special.expit(offset + theta * u[c.group])
        weight = c.trials * mu * (1.0 - mu)
        weight_slope = weight * (1.0 - 2.0 * mu)
        s = self._sum(weight)
        d = 1.0 + theta**2 * s
        at_mode = self._conditional_loglik(offset, theta, u)
        g_beta, g_theta, _ = self._score(offset, theta, u)
        # Modes: g_u(u*) = 0, so du*/dphi = -g_u,phi / g_uu with g_uu = 2 d.
        du_dbeta = -theta * self._sum(weight[:, None] * c.x) / d[:, None]
        du_dtheta = (self._sum(c.successes - c.trials * mu) - theta * u * s) / d
        slope = weight_slope * theta**2
        dd_dbeta = self._sum(slope[:, None] * (c.x + theta * du_dbeta[c.group]))
        dd_dtheta = 2.0 * theta * s + self._sum(slope * (u + theta * du_dtheta)[c.group])
        value = at_mode + np.log(d)
        grad_beta = g_beta + dd_dbeta / d[:, None]
        grad_theta = g_theta + dd_dtheta / d
        if self.quadrature:
            # u_k = u* + z_k / sqrt(d): the nodes move with the mode and with the curvature.
            scale = 1.0 / np.sqrt(d)
            ds_dbeta = -0.5 * scale[:, None] * dd_dbeta / d[:, None]
            ds_dtheta = -0.5 * scale * dd_dtheta / d
            terms, node_beta, node_theta = [], [], []
            for z, log_w in zip(self.nodes, self.log_weights, strict=True):
                node = u + z * scale
                k_beta, k_theta, k_u = self._score(offset, theta, node)
                terms.append(
                    log_w
                    - 0.5 * (self._conditional_loglik(offset, theta, node) - at_mode)
                    + 0.5 * z**2
                )
                node_beta.append(
                    -0.5 * (k_beta + k_u[:, None] * (du_dbeta + z * ds_dbeta) - g_beta)
                )
                node_theta.append(-0.5 * (k_theta + k_u * (du_dtheta + z * ds_dtheta) - g_theta))
            terms = np.column_stack(terms)
            log_total = special.logsumexp(terms, axis=1)
            share = np.exp(terms - log_total[:, None])  # each node's part of the integral
            value = value - 2.0 * log_total
            grad_beta = grad_beta - 2.0 * np.einsum("gk,kgp->gp", share, np.array(node_beta))
            grad_theta = grad_theta - 2.0 * np.einsum("gk,kg->g", share, np.array(node_theta))
        return float(value.sum()), np.append(grad_beta.sum(axis=0), grad_theta.sum())

    def value(self, params: np.ndarray) -> float:
        return self.value_and_gradient(params)[0]


@dataclass
class _Optimum:
    params: np.ndarray
    deviance: float
    gradient: np.ndarray
    hessian: np.ndarray
    converged: bool
    message: str


class Model:
    """The GLMM for a validated round-level frame (see :func:`analysis.data.load_rounds`)."""

    def __init__(self, rounds: pd.DataFrame, terms: tuple[str, ...] = FULL_TERMS):
        self.rounds = rounds
        self.terms = tuple(terms)
        self.opponents = tuple(o for o in OPPONENTS if (rounds["opponent"] == o).any())
        _check_estimable(rounds, self.opponents)
        self.exog, self.exog_names, self.assign = design_matrix(rounds, self.terms, self.opponents)
        participants = pd.Categorical(rounds[GROUPING].astype(str))
        self.participants = np.asarray(participants.categories)
        self.group = participants.codes.astype(np.int64)
        self.endog = rounds["success"].to_numpy(dtype=float)
        if np.linalg.matrix_rank(self.exog) < self.exog.shape[1]:
            raise DataError(
                "the design is rank deficient: some opponent x condition x block order combination "
                "is confounded (for example block order constant); the model cannot be estimated"
            )
        # Every design row is a function of opponent, condition and block order.
        pattern = (
            np.asarray(pd.Categorical(rounds["opponent"], categories=OPPONENTS).codes) * 2
            + np.asarray(pd.Categorical(rounds["condition"], categories=CONDITIONS).codes)
        ) * 3 + (rounds["block_order"].to_numpy() - 1)
        self._cells = _cells(self.exog, pattern.astype(np.int64), self.group, self.endog)

    @property
    def formula(self) -> str:
        return formula(self.terms)

    def fit(self, nagq: int = 1) -> Results:
        """Maximum likelihood; ``nagq`` > 1 uses that many adaptive Gauss–Hermite points."""
        if nagq < 1:
            raise ValueError("nagq must be at least 1")
        deviance = _Deviance(self._cells, len(self.participants), nagq)
        optimum = _minimise_deviance(deviance, self._start())
        return Results(self, optimum, nagq)

    def _start(self) -> np.ndarray:
        """Ordinary logistic regression for beta and sd 1, like lme4's first stage."""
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
        return np.append(beta, 1.0)


def _minimise_deviance(deviance: _Deviance, start: np.ndarray) -> _Optimum:
    """Quasi-Newton to the neighbourhood of the optimum, then Newton steps to polish it.

    The deviance is even in the sd (theta and -theta give the same fit with the modes negated), so
    the search runs unconstrained and reports |theta|; an optimum at 0 is a singular fit.
    """
    objective = deviance.value_and_gradient

    search = optimize.minimize(
        objective, start, jac=True, method="BFGS", options={"maxiter": 2000, "gtol": 1e-8}
    )
    params = search.x
    params[-1] = abs(params[-1])
    value, gradient = objective(params)
    hessian = _hessian(objective, params)
    for _ in range(20):
        if np.max(np.abs(gradient)) < 1e-9:
            break
        try:
            step = np.linalg.solve(hessian, gradient)
        except np.linalg.LinAlgError:
            break
        trial = params - step
        trial[-1] = abs(trial[-1])
        trial_value, trial_gradient = objective(trial)
        if trial_value > value + 1e-9:
            break
        params, value, gradient = trial, trial_value, trial_gradient
        hessian = _hessian(objective, params)
    if params[-1] < 1e-6:  # snap a vanishing sd onto the boundary if that is no worse
        at_zero = np.append(params[:-1], 0.0)
        zero_value, zero_gradient = objective(at_zero)
        if zero_value <= value + 1e-9:
            params, value, gradient = at_zero, zero_value, zero_gradient
            hessian = _hessian(objective, params)
    on_boundary = bool(params[-1] == 0.0)
    finite = bool(np.all(np.isfinite(params)) and np.isfinite(value))
    # At sd = 0 only the fixed effects' curvature must be positive (the sd cannot go below 0).
    curvature = hessian[:-1, :-1] if on_boundary else hessian
    positive = finite and bool(np.all(np.linalg.eigvalsh(curvature) > 0))
    small_gradient = finite and np.max(np.abs(gradient)) < _GRADIENT_TOLERANCE * max(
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
        message = (
            "converged (participant sd on its boundary 0: singular fit)"
            if on_boundary
            else "converged"
        )
    return _Optimum(params, value, gradient, hessian, converged, message)


def _hessian(objective, params: np.ndarray, h: float = 1e-5) -> np.ndarray:
    """Central differences of the gradient (the deviance is even in the sd, so they are valid at
    sd = 0 too); symmetrised."""
    n = len(params)
    hessian = np.empty((n, n))
    for i in range(n):
        up, down = params.copy(), params.copy()
        step = h * max(1.0, abs(params[i]))
        up[i] += step
        down[i] -= step
        hessian[i] = (objective(up)[1] - objective(down)[1]) / (2 * step)
    return (hessian + hessian.T) / 2


def _check_estimable(rounds: pd.DataFrame, opponents: tuple[str, ...]) -> None:
    """Refuse data whose maximum likelihood estimate does not exist, saying why."""
    if len(opponents) < 2:
        raise DataError(
            f"the rounds hold one opponent level only ({opponents[0]}); the model compares "
            "opponents, so it needs at least two"
        )
    conditions = [c for c in CONDITIONS if (rounds["condition"] == c).any()]
    if len(conditions) < 2:
        raise DataError(
            f"the rounds hold one condition only ({conditions[0]}); the model needs both "
            "collaboration and competition rounds"
        )
    cell = np.asarray(
        pd.Categorical(rounds["opponent"], categories=OPPONENTS).codes
    ) * 2 + np.asarray(pd.Categorical(rounds["condition"], categories=CONDITIONS).codes)
    trials = np.bincount(cell, minlength=6)
    successes = np.bincount(cell, weights=rounds["success"].to_numpy(float), minlength=6)
    for index in np.flatnonzero(trials):
        if successes[index] in (0, trials[index]):
            outcome = "successes" if successes[index] else "failures"
            opponent, condition = OPPONENTS[index // 2], CONDITIONS[index % 2]
            raise DataError(
                f"every {condition} round against {opponent} is one of the {outcome}: complete "
                "separation, the model cannot converge (its estimates run off to infinity)"
            )
    if rounds["participant_id"].nunique() < 2:
        raise DataError("the rounds hold one participant only; a random intercept needs several")


class Results:
    """A fitted GLMM: estimates, their covariance, and lme4-style summaries."""

    def __init__(self, model: Model, optimum: _Optimum, nagq: int):
        self.model = model
        self.nagq = nagq
        names = model.exog_names
        p = len(names)
        self.params = pd.Series(optimum.params[:p], index=names, name="estimate")
        self.sd_participant = float(optimum.params[-1])
        self.deviance = optimum.deviance
        self.llf = -optimum.deviance / 2.0
        self.converged = optimum.converged
        self.convergence_message = optimum.message
        self.gradient = optimum.gradient
        self.n_obs = len(model.endog)
        self.n_groups = len(model.participants)
        self._hessian = optimum.hessian
        self._cov = self._fixed_effect_covariance(optimum, p)

    def _fixed_effect_covariance(self, optimum: _Optimum, p: int) -> pd.DataFrame:
        """lme4's ``vcov`` for glmer: the beta block of the inverse of half the Hessian of the
        deviance in (theta, beta); at a singular fit theta is fixed at 0 (beta block only)."""
        hessian = optimum.hessian
        try:
            if self.sd_participant == 0.0:
                cov = np.linalg.inv(hessian[:p, :p] / 2.0)
            else:
                cov = np.linalg.inv(hessian / 2.0)[:p, :p]
        except np.linalg.LinAlgError:  # a fit that did not converge: no standard errors
            cov = np.full((p, p), np.nan)
        names = list(self.params.index)
        return pd.DataFrame((cov + cov.T) / 2.0, index=names, columns=names)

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
    def aic(self) -> float:
        return self.deviance + 2.0 * (len(self.params) + 1)

    @property
    def bic(self) -> float:
        return self.deviance + np.log(self.n_obs) * (len(self.params) + 1)

    @property
    def random_effects(self) -> pd.Series:
        """Conditional modes of each participant's intercept (lme4's ``ranef``)."""
        deviance = _Deviance(self.model._cells, self.n_groups, 1)
        u = deviance.update_modes(self.params.to_numpy(), self.sd_participant)
        return pd.Series(self.sd_participant * u, index=self.model.participants)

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
            " Groups         Name        Std.Dev.",
            f" {GROUPING:<14} (Intercept) {self.sd_participant:.4f}",
            f"Number of obs: {self.n_obs}, groups:  {GROUPING}, {self.n_groups}",
            "",
            "Fixed effects:",
            f"{'':<{width}} {'Estimate':>10} {'Std. Error':>10} {'z value':>8} {'Pr(>|z|)':>10}",
        ]
        for name, row in table.iterrows():
            lines.append(
                f"{name:<{width}} {row.estimate:10.5f} {row.se:10.5f} {row.z:8.3f} "
                f"{_format_p(row.p):>10}"
            )
        lines += ["", f"Convergence: {self.convergence_message}"]
        return "\n".join(lines)


def _format_p(p: float) -> str:
    return "<2e-16" if p < 2e-16 else f"{p:.3g}"
