# Reference numbers for the analysis parity tests, from lme4 + emmeans + car (Debian's r-cran-*).
#
# Rerun (from the repository root) after changing the datasets, the models or the analyses:
#   .venv/bin/python -m analysis.reference.make_datasets      # writes tests/analysis/fixtures/*.csv.gz
#                                                               # and models.json (the cases)
#   Rscript analysis/reference/glmm_reference.R [CASE ...]     # writes tests/analysis/fixtures/*.json
# (about 20 minutes on the 2-core machine, most of it the 200-participant dataset and the profile
# intervals; run it under nice -n 19 on a shared machine).
#
# Every case of tests/analysis/fixtures/models.json (a round-level dataset, SPEC section 4, and an
# lme4 formula; the paper's success ~ opponent * condition + block_order + (1 | participant_id)
# unless it names another) gets <case>.json with: the fit (fixed effects, theta, VarCorr as
# variances, SDs and correlations, logLik, AIC, BIC, deviance, isSingular and lme4's convergence
# messages), car::Anova Type II Wald chi-square tests, Type II likelihood-ratio tests (each term
# against the model without it, both without the terms that contain it) with R's anova() table of
# each pair of models, emmeans(pairwise ~ opponent | condition) with Tukey-adjusted p and 95 %
# intervals (log-odds and odds ratio) and the marginal means (log-odds and probability scale),
# where the model has those factors, a profile-likelihood interval for the first SD of every
# random-effect term (exactly, and as lme4's confint(method = "profile") interpolates it), the
# latent-scale ICC for a model of random intercepts, and an nAGQ = 5 fit for a single random
# intercept. The survey tests have their own script, survey_reference.R.
#
# Optimiser control: glmer's defaults stop bobyqa at rhoend = 2e-7 and PIRLS at tolPwrss = 1e-7,
# which leaves estimates a few 1e-6..1e-5 away from the optimum. The reference must be the optimum
# itself, so the fits below tighten both (rhoend 1e-10, tolPwrss 1e-12, maxfun 1e5) and then restart
# from the result once more; the standard errors come from the Hessian of the deviance at that
# point, as lme4's vcov takes them for nAGQ > 0.
#
# lme4's own Hessian carries finite-difference noise of about 1e-4 relative: its PIRLS returns the
# Laplace deviance with the Cholesky factor one iteration behind the final conditional modes (an
# error near 1e-6 that jumps as the iteration count changes, so deriv12's second differences with
# delta = 1e-4 amplify it; with tolPwrss = 1e-14 the devfun agrees with the exact Laplace deviance
# to 1e-10 but fails step-halving at perturbed points). So each reference also holds an "exact"
# variant: the Hessian of the Laplace deviance written out below with fully converged modes (any
# random-effects structure, from lme4's own Zt, Lambdat and Lind; checked against lme4's devfun at
# the optimum: laplace_check), and the Wald tests and contrasts recomputed with car and emmeans
# from that vcov (vcov. = ...). That is the reference; what lme4 reports with its default control
# (optimum, SEs, tests) is kept beside it as lme4_default.

suppressPackageStartupMessages({
  library(lme4)
  library(emmeans)
  library(car)
  library(jsonlite)
  library(minqa)
})

fixture_dir <- "tests/analysis/fixtures"
tight <- glmerControl(
  optimizer = "bobyqa", tolPwrss = 1e-12,
  optCtrl = list(maxfun = 1e5, rhobeg = 2e-4, rhoend = 1e-10)
)
manifest <- fromJSON(file.path(fixture_dir, "models.json"))

read_rounds <- function(path) {
  d <- read.csv(gzfile(path), stringsAsFactors = FALSE)
  d$participant_id <- factor(d$participant_id)
  d$opponent <- factor(d$opponent)            # R's default order: neg_te, non_te, pos_te
  d$condition <- factor(d$condition)          # collaboration, competition
  d$own_objective <- factor(d$own_objective)
  d$block_order <- as.numeric(d$block_order)  # one degree of freedom unless factor(block_order)
  # a blank partner_id (a round against the fallback agent) is NA: glmer's na.action (na.omit)
  # leaves the round out, and nobs() says how many it kept
  if (!is.null(d$partner_id)) d$partner_id <- factor(ifelse(d$partner_id == "", NA, d$partner_id))
  d
}

# The fixed terms and the random part of a formula, so that the likelihood-ratio refits keep the
# random effects (lme4 expands || into its terms first).
fixed_terms <- function(f) attr(terms(nobars(f)), "term.labels")
random_part <- function(f) {
  bars <- findbars(lme4:::expandDoubleVerts(f))
  paste0("(", vapply(bars, deparse1, ""), ")", collapse = " + ")
}
with_terms <- function(f, terms) {
  intercept <- attr(terms(nobars(f)), "intercept")
  as.formula(paste("success ~", paste(c(if (intercept) "1" else "0", terms), collapse = " + "),
                   "+", random_part(f)))
}

fit <- function(f, d, nAGQ = 1) {
  m <- glmer(f, data = d, family = binomial, nAGQ = nAGQ, control = tight)
  # lme4's default control takes another path and can reach a higher optimum where the tight
  # one stops on a boundary (dropouts, the random-slopes model without condition: -2892.252
  # tight, -2890.892 default, lme4's devfun agreeing): restart from the better of the two.
  default <- glmer(f, data = d, family = binomial, nAGQ = nAGQ)
  if (logLik(default) > logLik(m)) m <- default
  # Restart from the optimum: bobyqa's trust region is rebuilt, so it confirms or improves it.
  start <- list(theta = getME(m, "theta"), fixef = fixef(m))
  glmer(f, data = d, family = binomial, nAGQ = nAGQ, control = tight, start = start)
}

# The Laplace deviance as lme4 defines it, -2 log p(y | u) + |u|^2 + log det(Lambda'Z'WZ Lambda + I),
# with the modes solved by Newton's method (step-halving) to machine precision, for parameters
# c(theta, beta) and any random-effects structure.
laplace_deviance <- function(m) {
  X <- getME(m, "X")
  y <- getME(m, "y")
  Zt <- getME(m, "Zt")
  Lambdat <- getME(m, "Lambdat")
  Lind <- getME(m, "Lind")
  n_theta <- length(getME(m, "theta"))
  identity <- Diagonal(nrow(Zt))
  u <- numeric(nrow(Zt))
  function(p) {
    Lambdat@x <- p[seq_len(n_theta)][Lind]
    LtZt <- Lambdat %*% Zt
    offset <- drop(X %*% p[-seq_len(n_theta)])
    penalised <- function(v) {
      eta <- offset + drop(crossprod(LtZt, v))
      -2 * sum(y * eta - log1p(exp(eta))) + sum(v^2)
    }
    system <- function(v) {
      mu <- plogis(offset + drop(crossprod(LtZt, v)))
      forceSymmetric(tcrossprod(LtZt %*% Diagonal(x = sqrt(mu * (1 - mu))))) + identity
    }
    # Converged when the full Newton step is below 1e-13 (not a halved one: a step halved 30 times
    # is not convergence). A step may raise the penalised deviance by its rounding, 1e-12 relative:
    # with an absolute 1e-12 the large case's 75131.87 (rounding about 1e-11) failed the halving at
    # some perturbed points, stopping the modes up to 1e-4 short, and the Hessian's entries moved
    # by up to 0.47 (its SEs by up to 9e-4 relative).
    for (it in 1:200) {
      mu <- plogis(offset + drop(crossprod(LtZt, u)))
      newton <- step <- drop(solve(system(u), u - drop(LtZt %*% (y - mu))))
      before <- penalised(u)
      for (halving in 1:30)
        if (penalised(u - step) <= before + 1e-12 * max(1, abs(before))) break else step <- step / 2
      u <<- u - step
      if (max(abs(newton)) < 1e-13) break
    }
    penalised(u) + as.numeric(determinant(system(u), logarithm = TRUE)$modulus)
  }
}

# lme4's vcov (the fixed-effect block of the inverse of half the deviance's Hessian in (theta,
# beta)) from the exact Hessian. A boundary fit can leave the Hessian singular in theta (with a
# diagonal of T at 0 its column trades off against the next): that null space is dropped (a
# pseudo-inverse), which is what lme4's noisy inverse approximates.
exact_vcov <- function(m) {
  p <- c(getME(m, "theta"), fixef(m))
  H <- lme4:::deriv12(laplace_deviance(m), p, delta = 1e-4)$Hessian
  H <- (H + t(H)) / 2
  e <- eigen(H / 2, symmetric = TRUE)
  keep <- e$values > 1e-6 * max(abs(e$values))
  if (any(e$values < -1e-6 * max(abs(e$values)))) stop("the Hessian is not positive semidefinite")
  inverse <- e$vectors[, keep, drop = FALSE] %*% (t(e$vectors[, keep, drop = FALSE]) / e$values[keep])
  nb <- length(fixef(m))
  V <- inverse[length(p) - nb + seq_len(nb), length(p) - nb + seq_len(nb), drop = FALSE]
  dimnames(V) <- list(names(fixef(m)), names(fixef(m)))
  (V + t(V)) / 2
}

convergence <- function(m) {
  messages <- c(m@optinfo$conv$lme4$messages, m@optinfo$warnings)
  list(converged = length(m@optinfo$conv$lme4$messages) == 0 && m@optinfo$conv$opt == 0,
       singular = isSingular(m), messages = as.list(unlist(messages)))
}

fixef_table <- function(m, V = vcov(m)) {
  estimate <- fixef(m)
  se <- sqrt(diag(as.matrix(V)))
  z <- estimate / se
  lapply(setNames(seq_along(estimate), names(estimate)), function(i)
    list(estimate = unname(estimate[i]), se = unname(se[i]), z = unname(z[i]),
         p = 2 * pnorm(-abs(unname(z[i])))))
}

var_corr <- function(m) {
  v <- as.data.frame(VarCorr(m))
  lapply(seq_len(nrow(v)), function(i)
    list(grp = v$grp[i], var1 = v$var1[i], var2 = if (is.na(v$var2[i])) NULL else v$var2[i],
         vcov = v$vcov[i], sdcor = v$sdcor[i]))
}

relatives <- function(term, terms) {
  vars <- strsplit(term, ":")[[1]]
  terms[sapply(terms, function(t) t != term && all(vars %in% strsplit(t, ":")[[1]]))]
}

# Type II likelihood-ratio tests, and anova(smaller, larger) of each pair as R prints it.
lrt_tests <- function(d, f, full) {
  all_terms <- fixed_terms(f)
  lapply(all_terms, function(term) {
    larger_terms <- setdiff(all_terms, relatives(term, all_terms))
    larger <- if (identical(larger_terms, all_terms)) full else fit(with_terms(f, larger_terms), d)
    smaller <- fit(with_terms(f, setdiff(larger_terms, term)), d)
    a <- anova(smaller, larger)
    rows <- lapply(1:2, function(i)
      list(npar = a$npar[i], aic = a$AIC[i], bic = a$BIC[i], loglik = a$logLik[i],
           deviance = a$deviance[i], chisq = a$Chisq[i], df = a$Df[i],
           p = a[["Pr(>Chisq)"]][i]))
    list(term = term, chisq = a$Chisq[2], df = a$Df[2], p = a[["Pr(>Chisq)"]][2],
         models = rows)
  })
}

wald_tests <- function(m, V = vcov(m)) {
  a <- Anova(m, type = "II", vcov. = V)
  lapply(seq_len(nrow(a)), function(i)
    list(term = rownames(a)[i], chisq = a$Chisq[i], df = a$Df[i], p = a[["Pr(>Chisq)"]][i]))
}

# emmeans of opponent (within condition, where the model has both), as the paper's table; for a
# model without opponent, the means of condition (and no contrasts).
emm_spec <- function(f) {
  vars <- all.vars(nobars(f))
  if (!"opponent" %in% vars) return(if ("condition" %in% vars) ~ condition else NULL)
  if ("condition" %in% vars) ~ opponent | condition else ~ opponent
}

contrast_table <- function(m, spec, V = vcov(m)) {
  emm <- emmeans(m, spec, vcov. = V)
  s <- as.data.frame(summary(pairs(emm), infer = c(TRUE, TRUE), adjust = "tukey"))
  # The same contrasts as odds ratios: emmeans back-transforms the Tukey-adjusted interval.
  or <- as.data.frame(summary(pairs(emm), infer = c(TRUE, TRUE), adjust = "tukey",
                              type = "response"))
  lapply(seq_len(nrow(s)), function(i)
    list(condition = if (is.null(s$condition)) NULL else as.character(s$condition[i]),
         contrast = as.character(s$contrast[i]),
         estimate = s$estimate[i], se = s$SE[i], z = s$z.ratio[i], p_tukey = s$p.value[i],
         ci_low = s$asymp.LCL[i], ci_high = s$asymp.UCL[i],
         odds_ratio = or$odds.ratio[i], or_low = or$asymp.LCL[i], or_high = or$asymp.UCL[i]))
}

# Estimated marginal means: log-odds, and probability (type = "response": the delta-method SE, the
# interval computed on the logit scale and back-transformed).
marginal_means <- function(m, spec, V) {
  emm <- emmeans(m, spec, vcov. = V)
  link <- as.data.frame(summary(emm, infer = c(TRUE, FALSE)))
  response <- as.data.frame(summary(emm, type = "response", infer = c(TRUE, FALSE)))
  lapply(seq_len(nrow(link)), function(i)
    list(opponent = if (is.null(link$opponent)) NULL else as.character(link$opponent[i]),
         condition = if (is.null(link$condition)) NULL else as.character(link$condition[i]),
         emmean = link$emmean[i], se = link$SE[i], prob = response$prob[i],
         prob_se = response$SE[i], prob_low = response$asymp.LCL[i],
         prob_high = response$asymp.UCL[i]))
}

# Profile-likelihood 95 % interval of the first SD of each random-effect term (T[1, 1], theta's
# first entry of the term): exactly (the deviance minimised over every other parameter at each SD,
# by bobyqa on lme4's tightly converged devfun; the ends found by uniroot where it rises by
# qchisq(0.95, 1)), and as confint(method = "profile") gives it (a spline through its profile),
# with the exact profile's rise at lme4's ends minus the quantile (lme4_low_miss, lme4_high_miss:
# how far the spline's ends are off the profile; agq's high end 3.1447 misses by -0.021).
profile_intervals <- function(m, f, d) {
  devfun <- glmer(f, data = d, family = binomial, control = tight, devFunOnly = TRUE)
  optimum <- c(getME(m, "theta"), fixef(m))
  lower <- c(getME(m, "lower"), rep(-Inf, length(fixef(m))))
  best <- devfun(optimum)
  cutoff <- qchisq(0.95, 1)
  cnms <- getME(m, "cnms")
  firsts <- cumsum(c(1, vapply(cnms, function(n) length(n) * (length(n) + 1) / 2, 0)))
  firsts <- firsts[seq_along(cnms)]
  sig_names <- rownames(confint(m, parm = "theta_", method = "Wald", oldNames = FALSE))
  lapply(seq_along(cnms), function(k) {
    i <- firsts[k]
    rest <- optimum[-i]
    profiled <- function(sd) {
      objective <- function(r) devfun(append(r, sd, after = i - 1))
      o <- bobyqa(rest, objective, lower = lower[-i],
                  control = list(rhobeg = 1e-2, rhoend = 1e-8, maxfun = 1e5))
      rest <<- o$par
      o$fval - best - cutoff
    }
    lme4_ci <- tryCatch(
      confint(m, parm = i, method = "profile", oldNames = FALSE, quiet = TRUE),
      error = function(e) matrix(NA, 1, 2))
    # A root of the profile between a and b, starting from a bracket around lme4's end.
    end <- function(a, b, near) {
      rest <<- optimum[-i]
      if (!is.na(near)) {
        inner <- max(a, min(b, near - 0.01 * (b - a))); outer <- max(a, min(b, near + 0.01 * (b - a)))
        if (sign(profiled(inner)) != sign(profiled(outer)))
          return(uniroot(profiled, c(inner, outer), tol = 1e-9)$root)
        rest <<- optimum[-i]
      }
      uniroot(profiled, c(a, b), tol = 1e-9)$root
    }
    sd <- optimum[i]
    rest <- optimum[-i]
    low <- if (sd == 0 || profiled(0) < 0) 0 else end(0, sd, lme4_ci[1, 1])
    rest <- optimum[-i]
    top <- sd + 0.5
    while (profiled(top) < 0) top <- top * 2
    high <- end(sd, top, lme4_ci[1, 2])
    # How far the exact profile at lme4's spline ends is from the quantile (0 if the spline found
    # the crossing): the rise of the Laplace deviance there, minimised over the other parameters,
    # minus qchisq(0.95, 1). The exact deviance, not lme4's devfun: at agq's upper end devfun's
    # one-iteration-behind error is 2.9e-5 (5.2e-7 at the optimum), at tolPwrss 1e-13 5e-11.
    exact <- laplace_deviance(m)
    miss <- function(at) {
      if (is.na(at) || at <= 0) return(NULL)
      o <- bobyqa(optimum[-i], function(r) exact(append(r, at, after = i - 1)),
                  control = list(rhobeg = 1e-2, rhoend = 1e-9, maxfun = 1e5))
      o$fval - exact(optimum) - cutoff
    }
    # grp as as.data.frame(VarCorr(m)) names it (a repeated group, as from ||, is "g.1")
    list(grp = make.unique(names(cnms))[k], var1 = cnms[[k]][1], sd = unname(sd), low = low, high = high,
         lme4_low = unname(lme4_ci[1, 1]), lme4_high = unname(lme4_ci[1, 2]),
         lme4_low_miss = miss(lme4_ci[1, 1]), lme4_high_miss = miss(lme4_ci[1, 2]),
         lme4_name = sig_names[i])
  })
}

# Latent-scale ICC of each grouping factor of a model of random intercepts only.
icc <- function(m) {
  v <- as.data.frame(VarCorr(m))
  if (any(v$var1 != "(Intercept)") || any(!is.na(v$var2))) return(NULL)
  as.list(setNames(v$vcov / (sum(v$vcov) + pi^2 / 3), v$grp))
}

summary_of <- function(m, V = vcov(m)) {
  groups <- ngrps(m)
  c(list(loglik = as.numeric(logLik(m)), npar = attr(logLik(m), "df"), aic = AIC(m),
         # lme4's printed deviance (summary, anova): -2 logLik; deviance(m) of a glmer fit is the
         # conditional one (squared deviance residuals at the modes), another number
         bic = BIC(m), deviance = -2 * as.numeric(logLik(m)), theta = unname(getME(m, "theta")),
         sd_participant = {
           v <- as.data.frame(VarCorr(m))
           s <- v$sdcor[v$grp == "participant_id" & v$var1 == "(Intercept)" & is.na(v$var2)]
           if (length(s)) s[1] else NULL
         },
         var_corr = var_corr(m), n_obs = nobs(m),
         n_groups = unname(groups[["participant_id"]]), groups = as.list(groups),
         fixef = fixef_table(m, V)),
    convergence(m))
}

# Cases named on the command line (e.g. Rscript glmm_reference.R small slopes), or every one.
names_given <- commandArgs(trailingOnly = TRUE)
cases <- if (length(names_given)) names_given else names(manifest$cases)
for (name in cases) {
  case <- manifest$cases[[name]]
  f <- as.formula(if (is.null(case$formula)) manifest$default_formula else case$formula)
  d <- read_rounds(file.path(fixture_dir, paste0(case$dataset, ".csv.gz")))
  m <- fit(f, d)
  default_fit <- glmer(f, data = d, family = binomial)
  V <- exact_vcov(m)
  devfun <- glmer(f, data = d, family = binomial, control = tight, devFunOnly = TRUE)
  # At tolPwrss 1e-14 PIRLS can fail its step-halving at machine precision; 1e-13 is then tried.
  lme4_deviance <- function(tol) {
    environment(devfun)$tolPwrss <- tol
    tryCatch(devfun(optimum), error = function(e) NA_real_)
  }
  optimum <- c(getME(m, "theta"), fixef(m))
  spec <- emm_spec(f)
  scalar <- length(getME(m, "theta")) == 1
  reference <- c(
    list(case = name, dataset = paste0(case$dataset, ".csv.gz"), formula = deparse1(f),
         r_version = R.version.string, lme4 = as.character(packageVersion("lme4")),
         emmeans = as.character(packageVersion("emmeans")),
         car = as.character(packageVersion("car"))),
    summary_of(m, V),
    list(anova = wald_tests(m, V), lrt = lrt_tests(d, f, m),
         contrasts = if (is.null(spec) || !"opponent" %in% all.vars(spec)) list() else
           contrast_table(m, spec, V),
         marginal_means = if (is.null(spec)) list() else marginal_means(m, spec, V),
         profile = profile_intervals(m, f, d), icc = icc(m),
         laplace_check = laplace_deviance(m)(optimum) -
           c(na.omit(c(lme4_deviance(1e-14), lme4_deviance(1e-13))), NA)[1],
         lme4_default = c(summary_of(default_fit),
                          list(anova = wald_tests(default_fit),
                               contrasts = if (is.null(spec) || !"opponent" %in% all.vars(spec))
                                 list() else contrast_table(default_fit, spec))),
         nagq5 = if (scalar) summary_of(fit(f, d, nAGQ = 5)) else NULL)
  )
  write(toJSON(reference, auto_unbox = TRUE, digits = NA, pretty = TRUE, null = "null", na = "null"),
        file.path(fixture_dir, paste0(name, ".json")))
  cat("wrote", name, "\n")
}
