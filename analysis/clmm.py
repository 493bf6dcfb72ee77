"""The ordinal mixed model of a Likert item, as ``ordinal::clmm`` fits it, without R.

``response ~ opponent + (1 | participant_id)``: a cumulative link model, logit link, flexible
thresholds, a random intercept per participant, by maximum likelihood with the Laplace
approximation (clmm's default, nAGQ = 1). In ordinal's parameterisation

    logit P(response <= j) = theta_j - x'beta - b,    b ~ N(0, sd_participant^2),

so a positive coefficient moves answers up the scale. Every answer of the item is used (a
participant who rated some opponents only still counts), the response levels are those present
(the threshold "1|3" when nobody answered 2), and opponents are treatment-coded against the first
present in alphabetical order, as R's factors are.

The Laplace deviance has an exact gradient here (the participants' conditional modes and their
curvature move with the parameters: implicit differentiation, with the third derivative of each
answer's log-probability), so the search ends far closer to the optimum than clmm's own, whose
inner loop stops at a gradient of 1e-4 (see analysis/reference/survey_reference.R). Standard errors
come from the inverse Hessian, by central differences of that gradient, as clmm's come from a
numerical Hessian.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import optimize, special

from analysis.data import opponent_levels

_MODE_TOLERANCE = 1e-12
_GRADIENT_TOLERANCE = 1e-6


@dataclass(frozen=True)
class OrdinalFit:
    """A fitted CLMM, named as ordinal names it: thresholds "1|2", ..., then "opponentnon_te"."""

    coef: dict[str, float]
    se: dict[str, float]
    sd_participant: float
    loglik: float
    n_obs: int
    n_participants: int
    converged: bool

    def to_json(self) -> dict:
        return {
            "coef": self.coef,
            "se": self.se,
            "sd_participant": self.sd_participant,
            "loglik": self.loglik,
            "n_obs": self.n_obs,
            "n_participants": self.n_participants,
            "converged": self.converged,
        }


def _derivatives(x: np.ndarray):
    """The logistic density and its first two derivatives at x (0 at ±inf)."""
    p = special.expit(x)
    f = p * (1.0 - p)
    return f, f * (1.0 - 2.0 * p), f * (1.0 - 6.0 * p + 6.0 * p * p)


class _Deviance:
    """-log L (Laplace) of one item's answers and its gradient in (thresholds, beta, log sd)."""

    def __init__(self, category: np.ndarray, x: np.ndarray, group: np.ndarray, n_groups: int):
        self.category = category  # 0 .. levels - 1
        self.x = x
        self.group = group
        self.n_groups = n_groups
        self.n_thresholds = int(category.max())
        self.modes = np.zeros(n_groups)
        # Sums per participant as one product (a few dozen answers each: cheaper than bincount).
        self._members = (group == np.arange(n_groups)[:, None]).astype(float)

    def _sum(self, values: np.ndarray) -> np.ndarray:
        return self._members @ values

    def _log_p(self, thresholds: np.ndarray, shift: np.ndarray) -> np.ndarray:
        return self._answers(thresholds, shift, log_only=True)

    def _answers(self, thresholds: np.ndarray, shift: np.ndarray, log_only: bool = False):
        """Per answer: log p, and the derivatives of log p in a common shift of both its bounds
        (g1, g2, g3), with the bounds' densities (for the thresholds' derivatives)."""
        padded = np.r_[-np.inf, thresholds, np.inf]
        upper = padded[self.category + 1] + shift
        lower = padded[self.category] + shift
        # The difference of two upper-tail probabilities where both bounds are above 0, to keep
        # the digits of answers near the top of the scale.
        top = lower > 0
        p = np.where(
            top,
            special.expit(-lower) - special.expit(-upper),
            special.expit(upper) - special.expit(lower),
        )
        if log_only:
            return np.log(p)
        fu, fu1, fu2 = _derivatives(upper)
        fl, fl1, fl2 = _derivatives(lower)
        g1 = (fu - fl) / p
        g2 = (fu1 - fl1) / p - g1**2
        g3 = (fu2 - fl2) / p - 3.0 * g1 * g2 - g1**3
        return np.log(p), g1, g2, g3, (fu, fu1, fu2), (fl, fl1, fl2), p

    def update_modes(self, thresholds: np.ndarray, beta: np.ndarray, sd: float) -> np.ndarray:
        """Each participant's conditional mode u (b = sd u), by Newton's method (log p is concave
        in u, so a halved step always descends in the end)."""
        u = self.modes.copy()
        eta = self.x @ beta
        for _ in range(100):
            log_p, g1, g2, *_ = self._answers(thresholds, -eta - sd * u[self.group])
            gradient = sd * self._sum(g1) + u
            curvature = 1.0 - sd**2 * self._sum(g2)
            step = gradient / curvature
            before = -self._sum(log_p) + u**2 / 2
            for _ in range(30):
                trial = u - step
                after = -self._sum(self._log_p(thresholds, -eta - sd * trial[self.group]))
                worse = after + trial**2 / 2 > before + 1e-12
                if not worse.any():
                    break
                step = np.where(worse, step / 2, step)
            u = trial
            if np.max(np.abs(step)) < _MODE_TOLERANCE:
                break
        self.modes = u
        return u

    def value_and_gradient(self, params: np.ndarray) -> tuple[float, np.ndarray]:
        k, p = self.n_thresholds, self.x.shape[1]
        thresholds, beta, tau = params[:k], params[k : k + p], params[-1]
        if np.any(np.diff(thresholds) <= 0):
            return np.inf, np.full_like(params, np.nan)
        sd = float(np.exp(tau))
        u = self.update_modes(thresholds, beta, sd)
        ug = u[self.group]
        log_p, g1, g2, g3, upper, lower, prob = self._answers(thresholds, -self.x @ beta - sd * ug)
        s2, s3 = self._sum(g2), self._sum(g3)
        d = 1.0 - sd**2 * s2  # the curvature of each participant's h(u) at its mode
        value = float(np.sum(-self._sum(log_p) + u**2 / 2 + 0.5 * np.log(d)))
        d_u = sd**3 * s3  # dD/du
        # Per participant: dh/dphi, d(dh/du)/dphi and dD/dphi, for beta, sd and the thresholds.
        h_beta = self._group_sum(g1[:, None] * self.x)
        hu_beta = -sd * self._group_sum(g2[:, None] * self.x)
        d_beta = sd**2 * self._group_sum(g3[:, None] * self.x)
        h_sd = self._sum(g1 * ug)
        hu_sd = self._sum(g1) - sd * u * s2
        d_sd = -2.0 * sd * s2 + sd**2 * u * s3
        h_theta, hu_theta, d_theta = self._threshold_terms(g1, g2, upper, lower, prob, sd)

        def total(h, hu, dd):
            shape = (-1, 1) if h.ndim == 2 else (-1,)
            mode_moves = -hu / d.reshape(shape)
            return np.sum(h + (dd + d_u.reshape(shape) * mode_moves) / (2 * d.reshape(shape)), 0)

        gradient = np.r_[
            total(h_theta, hu_theta, d_theta),
            total(h_beta, hu_beta, d_beta),
            sd * total(h_sd, hu_sd, d_sd),  # in log sd
        ]
        return value, gradient

    def _group_sum(self, values: np.ndarray) -> np.ndarray:
        return self._members @ values

    def _threshold_terms(self, g1, g2, upper, lower, prob, sd):
        """dh/dtheta_k, d(dh/du)/dtheta_k and dD/dtheta_k per participant: an answer in category
        j moves with theta_j through its upper bound and with theta_(j-1) through its lower."""
        k = self.n_thresholds
        h = np.zeros((self.n_groups, k))
        hu, dd = h.copy(), h.copy()
        for bound, sign, index in ((upper, 1.0, self.category), (lower, -1.0, self.category - 1)):
            f, f1, f2 = bound
            t0 = sign * f / prob
            t1 = sign * f1 / prob - t0 * g1
            t2 = sign * f2 / prob - 2.0 * sign * f1 * g1 / prob + t0 * g1**2 - t0 * g2
            present = (index >= 0) & (index < k)
            cell = self.group[present] * k + index[present]
            for out, values in ((h, -t0), (hu, sd * t1), (dd, -(sd**2) * t2)):
                out += np.bincount(cell, values[present], self.n_groups * k).reshape(-1, k)
        return h, hu, dd


def fit_clmm(answers: pd.DataFrame) -> OrdinalFit | None:
    """The CLMM of one item's answers (participant_id, opponent, response); None when it cannot
    be fitted: fewer than two response levels, two opponents or two participants."""
    answers = answers.dropna(subset=["response"])
    levels = np.sort(answers["response"].unique())
    opponents = [
        o for o in opponent_levels(answers["opponent"]) if (answers["opponent"] == o).any()
    ]
    participants = pd.Categorical(answers["participant_id"].astype(str))
    if len(levels) < 2 or len(opponents) < 2 or len(participants.categories) < 2:
        return None
    category = np.searchsorted(levels, answers["response"].to_numpy())
    opponent = answers["opponent"].astype(str).to_numpy()
    x = np.column_stack([(opponent == o).astype(float) for o in opponents[1:]])
    deviance = _Deviance(
        category, x, participants.codes.astype(np.int64), len(participants.categories)
    )
    params, free = _minimise(deviance, _start(category, x.shape[1]))
    value, gradient = deviance.value_and_gradient(params)
    try:
        se = np.sqrt(np.diag(np.linalg.inv(_hessian(deviance, params, free))))
    except np.linalg.LinAlgError:
        se = np.full(int(free.sum()), np.nan)
    names = [f"{a:g}|{b:g}" for a, b in itertools.pairwise(levels)]
    names += [f"opponent{o}" for o in opponents[1:]]
    return OrdinalFit(
        coef=dict(zip(names, map(float, params[:-1]), strict=True)),
        se=dict(zip(names, map(float, se[: len(names)]), strict=True)),
        sd_participant=float(np.exp(params[-1])),
        loglik=-value,
        n_obs=len(answers),
        n_participants=len(participants.categories),
        converged=bool(np.isfinite(value) and np.max(np.abs(gradient[free])) < _GRADIENT_TOLERANCE),
    )


def _start(category: np.ndarray, n_beta: int) -> np.ndarray:
    """Thresholds at the logits of the answers' cumulative shares, no opponent effect, sd 1."""
    shares = np.cumsum(np.bincount(category)) / len(category)
    return np.r_[special.logit(shares[:-1]), np.zeros(n_beta), 0.0]


def _minimise(deviance: _Deviance, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quasi-Newton, then Newton steps on the central-difference Hessian of the exact gradient;
    the parameters and which of them are free. A participant SD running towards 0 (its log
    towards -inf) is put on its boundary, 0, when that is no worse (a singular fit, as lme4 says;
    clmm stops at some tiny SD instead), and the rest are polished with it held there."""
    search = optimize.minimize(
        deviance.value_and_gradient,
        start,
        jac=True,
        method="BFGS",
        options={"maxiter": 2000, "gtol": 1e-9},
    )
    params, free = search.x, np.ones(len(start), dtype=bool)
    value, gradient = deviance.value_and_gradient(params)
    if params[-1] < np.log(1e-3):
        at_zero = np.r_[params[:-1], -np.inf]
        if deviance.value_and_gradient(at_zero)[0] <= value + 1e-9:
            params, free[-1] = at_zero, False
            value, gradient = deviance.value_and_gradient(params)
    for _ in range(20):
        if np.max(np.abs(gradient[free])) < 1e-10:
            break
        try:
            step = np.linalg.solve(_hessian(deviance, params, free), gradient[free])
        except np.linalg.LinAlgError:
            break
        trial = params.copy()
        trial[free] -= step
        trial_value, trial_gradient = deviance.value_and_gradient(trial)
        if not trial_value <= value + 1e-12:
            break
        params, value, gradient = trial, trial_value, trial_gradient
    return params, free


def _hessian(
    deviance: _Deviance, params: np.ndarray, free: np.ndarray, h: float = 1e-5
) -> np.ndarray:
    """The Hessian in the free parameters: central differences of the exact gradient."""
    columns = []
    for i in np.flatnonzero(free):
        up, down = params.copy(), params.copy()
        step = h * max(1.0, abs(params[i]))
        up[i] += step
        down[i] -= step
        difference = deviance.value_and_gradient(up)[1] - deviance.value_and_gradient(down)[1]
        columns.append(difference[free] / (2 * step))
    hessian = np.array(columns)
    return (hessian + hessian.T) / 2
