# Reference numbers for the analysis parity tests, from lme4 + emmeans + car (Debian's r-cran-*).
#
# Rerun (from the repository root) after changing the datasets or the analyses:
#   .venv/bin/python -m analysis.reference.make_datasets      # writes tests/analysis/fixtures/*.csv.gz
#   Rscript analysis/reference/glmm_reference.R [NAME ...]     # writes tests/analysis/fixtures/*.json
# (about 6 minutes on the 2-core machine, most of it the 200-participant dataset; run it under
# nice -n 19 on a shared machine).
#
# Every dataset tests/analysis/fixtures/<name>.csv.gz (round level, SPEC section 4) gets
# <name>.json with: the fit of success ~ opponent * condition + block_order + (1 | participant_id),
# car::Anova Type II Wald chi-square tests, Type II likelihood-ratio tests (each term against the
# model without it, both without the terms that contain it), emmeans(pairwise ~ opponent | condition)
# with Tukey-adjusted p and 95 % intervals (log-odds and odds ratio), the marginal means per
# opponent x condition (log-odds and probability scale), and an nAGQ = 5 fit. The survey tests
# have their own script, survey_reference.R.
#
# Optimiser control: glmer's defaults stop bobyqa at rhoend = 2e-7 and PIRLS at tolPwrss = 1e-7,
# which leaves estimates a few 1e-6..1e-5 away from the optimum. The reference must be the optimum
# itself, so the fits below tighten both (rhoend 1e-10, tolPwrss 1e-12, maxfun 1e5) and then restart
# from the result once more; the standard errors come from lme4's own finite-difference Hessian at
# that point (vcov's default use.hessian = TRUE for nAGQ > 0).
#
# That Hessian carries finite-difference noise of about 1e-4 relative: lme4's PIRLS returns the
# Laplace deviance with the Cholesky factor one iteration behind the final conditional modes (an
# error near 1e-6 that jumps as the iteration count changes, so deriv12's second differences with
# delta = 1e-4 amplify it; with tolPwrss = 1e-14 the devfun agrees with the exact Laplace deviance
# to 1e-10 but fails step-halving at perturbed points). So each reference also holds an "exact"
# variant: the Hessian of the Laplace deviance written out below with fully converged modes
# (checked against lme4's devfun at the optimum: laplace_check), and the Wald tests and contrasts
# recomputed with car and emmeans from that vcov. (vcov. = ...). That is the reference; what
# lme4 reports with its default control (optimum, SEs, tests) is kept beside it as lme4_default.

suppressPackageStartupMessages({
  library(lme4)
  library(emmeans)
  library(car)
  library(jsonlite)
})

fixture_dir <- "tests/analysis/fixtures"
tight <- glmerControl(
  optimizer = "bobyqa", tolPwrss = 1e-12,
  optCtrl = list(maxfun = 1e5, rhobeg = 2e-4, rhoend = 1e-10)
)
full_terms <- c("opponent", "condition", "block_order", "opponent:condition")

read_rounds <- function(path) {
  d <- read.csv(gzfile(path), stringsAsFactors = FALSE)
  d$participant_id <- factor(d$participant_id)
  d$opponent <- factor(d$opponent)            # R's default order: neg_te, non_te, pos_te
  d$condition <- factor(d$condition)          # collaboration, competition
  d$block_order <- as.numeric(d$block_order)  # one degree of freedom
  d
}

model_formula <- function(terms) {
  as.formula(paste("success ~", paste(c("1", terms), collapse = " + "), "+ (1 | participant_id)"))
}

fit <- function(terms, d, nAGQ = 1) {
  m <- glmer(model_formula(terms), data = d, family = binomial, nAGQ = nAGQ, control = tight)
  # Restart from the optimum: bobyqa's trust region is rebuilt, so it confirms or improves it.
  start <- list(theta = getME(m, "theta"), fixef = fixef(m))
  glmer(model_formula(terms), data = d, family = binomial, nAGQ = nAGQ, control = tight,
        start = start)
}

# The Laplace deviance of a scalar random intercept, as lme4 defines it, with modes solved by
# Newton's method to machine precision: -2 log p(y | u) + |u|^2 + log det(1 + theta^2 Z'WZ).
laplace_deviance <- function(m) {
  X <- getME(m, "X")
  y <- getME(m, "y")
  g <- as.integer(getME(m, "flist")[[1]])
  u <- numeric(max(g))
  function(p) {
    theta <- p[1]
    offset <- drop(X %*% p[-1])
    for (it in 1:100) {
      mu <- plogis(offset + theta * u[g])
      grad <- -theta * rowsum(y - mu, g)[, 1] + u
      curv <- theta^2 * rowsum(mu * (1 - mu), g)[, 1] + 1
      u <<- u - grad / curv
      if (max(abs(grad / curv)) < 1e-13) break
    }
    eta <- offset + theta * u[g]
    mu <- plogis(eta)
    -2 * sum(y * eta - log1p(exp(eta))) + sum(u^2) +
      sum(log(1 + theta^2 * rowsum(mu * (1 - mu), g)[, 1]))
  }
}

exact_vcov <- function(m) {
  p <- c(getME(m, "theta"), fixef(m))
  H <- lme4:::deriv12(laplace_deviance(m), p, delta = 1e-4)$Hessian
  V <- solve(H / 2)[-1, -1]
  dimnames(V) <- list(names(fixef(m)), names(fixef(m)))
  (V + t(V)) / 2
}

convergence <- function(m) {
  messages <- c(m@optinfo$conv$lme4$messages, m@optinfo$warnings)
  list(converged = length(m@optinfo$conv$lme4$messages) == 0 && m@optinfo$conv$opt == 0,
       messages = as.list(unlist(messages)))
}

fixef_table <- function(m, V = vcov(m)) {
  estimate <- fixef(m)
  se <- sqrt(diag(as.matrix(V)))
  z <- estimate / se
  lapply(setNames(seq_along(estimate), names(estimate)), function(i)
    list(estimate = unname(estimate[i]), se = unname(se[i]), z = unname(z[i]),
         p = 2 * pnorm(-abs(unname(z[i])))))
}

relatives <- function(term, terms) {
  vars <- strsplit(term, ":")[[1]]
  terms[sapply(terms, function(t) t != term && all(vars %in% strsplit(t, ":")[[1]]))]
}

lrt_tests <- function(d, full) {
  lapply(full_terms, function(term) {
    larger_terms <- setdiff(full_terms, relatives(term, full_terms))
    larger <- if (identical(larger_terms, full_terms)) full else fit(larger_terms, d)
    smaller <- fit(setdiff(larger_terms, term), d)
    a <- anova(smaller, larger)
    list(term = term, chisq = a$Chisq[2], df = a$Df[2], p = a[["Pr(>Chisq)"]][2])
  })
}

wald_tests <- function(m, V = vcov(m)) {
  a <- Anova(m, type = "II", vcov. = V)
  lapply(seq_len(nrow(a)), function(i)
    list(term = rownames(a)[i], chisq = a$Chisq[i], df = a$Df[i], p = a[["Pr(>Chisq)"]][i]))
}

contrast_table <- function(m, V = vcov(m)) {
  emm <- emmeans(m, ~ opponent | condition, vcov. = V)
  s <- as.data.frame(summary(pairs(emm), infer = c(TRUE, TRUE), adjust = "tukey"))
  # The same contrasts as odds ratios: emmeans back-transforms the Tukey-adjusted interval.
  or <- as.data.frame(summary(pairs(emm), infer = c(TRUE, TRUE), adjust = "tukey",
                              type = "response"))
  lapply(seq_len(nrow(s)), function(i)
    list(condition = as.character(s$condition[i]), contrast = as.character(s$contrast[i]),
         estimate = s$estimate[i], se = s$SE[i], z = s$z.ratio[i], p_tukey = s$p.value[i],
         ci_low = s$asymp.LCL[i], ci_high = s$asymp.UCL[i],
         odds_ratio = or$odds.ratio[i], or_low = or$asymp.LCL[i], or_high = or$asymp.UCL[i]))
}

# Estimated marginal means per opponent x condition: log-odds, and probability (type =
# "response": the delta-method SE, the interval computed on the logit scale and back-transformed).
marginal_means <- function(m, V) {
  emm <- emmeans(m, ~ opponent | condition, vcov. = V)
  link <- as.data.frame(summary(emm, infer = c(TRUE, FALSE)))
  response <- as.data.frame(summary(emm, type = "response", infer = c(TRUE, FALSE)))
  lapply(seq_len(nrow(link)), function(i)
    list(opponent = as.character(link$opponent[i]), condition = as.character(link$condition[i]),
         emmean = link$emmean[i], se = link$SE[i], prob = response$prob[i],
         prob_se = response$SE[i], prob_low = response$asymp.LCL[i],
         prob_high = response$asymp.UCL[i]))
}

summary_of <- function(m, V = vcov(m)) {
  c(list(loglik = as.numeric(logLik(m)), sd_participant = unname(getME(m, "theta")),
         n_obs = nobs(m), n_groups = unname(ngrps(m)), fixef = fixef_table(m, V)),
    convergence(m))
}

# Datasets named on the command line (e.g. Rscript glmm_reference.R small agq), or every one.
names_given <- commandArgs(trailingOnly = TRUE)
paths <- if (length(names_given)) file.path(fixture_dir, paste0(names_given, ".csv.gz")) else
  Sys.glob(file.path(fixture_dir, "*.csv.gz"))
for (path in paths) {
  name <- sub("\\.csv\\.gz$", "", basename(path))
  if (grepl("_surveys$", name)) next
  d <- read_rounds(path)
  m <- fit(full_terms, d)
  default_fit <- glmer(model_formula(full_terms), data = d, family = binomial)
  V <- exact_vcov(m)
  devfun <- glmer(model_formula(full_terms), data = d, family = binomial, control = tight,
                  devFunOnly = TRUE)
  # At tolPwrss 1e-14 PIRLS can fail its step-halving at machine precision; 1e-13 is then tried.
  lme4_deviance <- function(tol) {
    environment(devfun)$tolPwrss <- tol
    tryCatch(devfun(optimum), error = function(e) NA_real_)
  }
  optimum <- c(getME(m, "theta"), fixef(m))
  reference <- c(
    list(dataset = basename(path), r_version = R.version.string,
         lme4 = as.character(packageVersion("lme4")),
         emmeans = as.character(packageVersion("emmeans")),
         car = as.character(packageVersion("car"))),
    summary_of(m, V),
    list(anova = wald_tests(m, V), lrt = lrt_tests(d, m), contrasts = contrast_table(m, V),
         marginal_means = marginal_means(m, V),
         laplace_check = laplace_deviance(m)(optimum) -
           c(na.omit(c(lme4_deviance(1e-14), lme4_deviance(1e-13))), NA)[1],
         lme4_default = c(summary_of(default_fit),
                          list(anova = wald_tests(default_fit),
                               contrasts = contrast_table(default_fit))),
         nagq5 = summary_of(fit(full_terms, d, nAGQ = 5)))
  )
  write(toJSON(reference, auto_unbox = TRUE, digits = NA, pretty = TRUE),
        file.path(fixture_dir, paste0(name, ".json")))
  cat("wrote", name, "\n")
}
