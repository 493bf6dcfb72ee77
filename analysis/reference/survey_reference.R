# Reference numbers for the survey parity tests, from base R (stats), car, ordinal and numDeriv
# (Debian's r-cran-car, r-cran-ordinal), and effectsize where it is installed (r-cran-effectsize).
#
# Rerun (from the repository root) after changing the datasets or the tests:
#   .venv/bin/python -m analysis.reference.make_datasets      # writes tests/analysis/fixtures/*.csv.gz
#   Rscript analysis/reference/survey_reference.R [NAME ...]   # writes *_surveys.json (a minute)
#
# A blank response (an empty cell) is a missing answer: its row is dropped before anything else.
# Every tests/analysis/fixtures/<name>_surveys.csv.gz (long form: participant_id, opponent,
# block_order, item, response) gets <name>_surveys.json with, per item, on the participants who
# rated every opponent on it:
# - the one-way repeated-measures ANOVA: aov(response ~ opponent + Error(participant_id/opponent));
#   partial and generalised eta squared from its strata's sums of squares;
# - sphericity: car::Anova on the multivariate lm of the per-participant answers (one column per
#   opponent; idata/idesign ~ opponent), whose summary gives Mauchly's W and p, the
#   Greenhouse-Geisser and Huynh-Feldt epsilons and corrected p (car reports HF eps uncapped and
#   uses min(1, eps) for its p);
# - friedman.test on the same participants, Kendall's W = chi-squared / (n (k - 1));
# - wilcox.test(paired = TRUE) for each pair of opponents (R's defaults: exact below 50 pairs
#   without ties or zeros, else the normal approximation with continuity correction), Holm within
#   the item (p.adjust), and the matched-pairs rank-biserial r: effectsize::rank_biserial(paired =
#   TRUE) where installed, else its definition (T+ - T-) / (T+ + T-) from wilcox.test's V = T+
#   (zero differences dropped; the fixtures' JSON says which: "rank_biserial");
# - t.test(paired = TRUE) for each pair, Holm within the item, its 95 % interval of the mean
#   difference, and d_z = mean / sd of the differences;
# and across items, Holm of the Greenhouse-Geisser p (with two opponents also of the paired t-test's
# and of the Wilcoxon test's p: paired_holm_items). Also the paper's one-way ANOVA across
# opponents (every answer, as independent groups), kept for comparison.
#
# And, on every answer of the item (participants who rated some opponents only included), the
# ordinal mixed model clmm(ordered(response) ~ opponent + (1 | participant_id)), logit link,
# Laplace. clmm's own numbers ("clmm_default") stop short of the optimum: its conditional modes
# are only solved to a gradient of 1e-4, and its Hessian is second differences with a fixed step
# of 1e-4 over that noise, so its standard errors can be off by half on a small item (pair_surveys'
# strategy_understanding: 0.81, 1.15, 1.95 with inner tolerances 1e-10, 1e-9, 1e-8). "clmm" is
# therefore ordinal's own Laplace objective (getNLA.ssr, the code clmm fits a single random
# intercept with) minimised by clmm's nlminb with the inner tolerance at 1e-10 and rel.tol 1e-14,
# then with the inner tolerance at 1e-12 by Newton steps on numDeriv's (Richardson) gradient and
# Hessian until the gradient is below 1e-8 or a step no longer descends (nlminb leaves up to
# 5e-3); standard errors from that Hessian. numDeriv's steps are absolute (the parameters are
# offsets from the current ones, all 0: its default step is relative, 1e-4 of the value, so 6e-7
# on a coefficient of 0.006, small_surveys' intent_clarity, and its gradient there was 8e-4 off)
# and large, 0.03 then 0.015 with one Richardson step: the objective carries noise of about 1e-10
# (second differences of steps 1e-6), which smaller steps amplify (there, steps from 0.003 and
# three Richardson steps move the SEs by 4e-4; from 0.03 with two, by 1e-6). That objective is
# itself a little off: its log-determinant term takes the conditional modes' curvature from the
# Newton iterate before the last (ordinal's C loop NRalgv3 keeps the Hessian of the step it took),
# so where that iterate was not yet close the log-likelihood is off by up to 1.2e-7 (small_surveys'
# enjoyment, against an independent complex-step evaluation) and the SEs by up to 1.5e-4; the
# parity tests' tolerances (tests/analysis/reference.py) allow for that. An SD below 1e-4 is a
# boundary fit: it is held where it is and left out of the Hessian, as clmm does at a bound.

suppressPackageStartupMessages({
  library(car)
  library(jsonlite)
  library(numDeriv)
  library(ordinal)
})

fixture_dir <- "tests/analysis/fixtures"
has_effectsize <- requireNamespace("effectsize", quietly = TRUE)

tight <- clmm.control(gradTol = 1e-10, maxIter = 1000, rel.tol = 1e-14, eval.max = 10000,
                      iter.max = 10000, innerCtrl = "noWarn")

ordinal_fits <- function(d) {
  d$response <- factor(d$response, ordered = TRUE)  # the levels present
  model <- response ~ opponent + (1 | participant_id)
  default <- suppressWarnings(clmm(model, data = d, link = "logit"))
  names <- names(coef(default))
  clmm_default <- list(
    coef = as.list(coef(default)),
    se = as.list(tryCatch(sqrt(diag(vcov(default)))[names],
                          error = function(e) setNames(rep(NA, length(names)), names))),
    sd_participant = unname(default$ST[[1]][1, 1]), loglik = default$logLik
  )
  rho <- clmm(model, data = d, link = "logit", control = tight, doFit = FALSE)
  suppressWarnings(ordinal:::clmm.fit.ssr(rho, control = tight$optCtrl))
  rho$ctrl$gradTol <- 1e-12
  par <- rho$par
  nla <- function(p) ordinal:::getNLA.ssr(rho, p)
  sd <- exp(par[length(par)])
  free <- if (sd < 1e-4) seq_along(names) else seq_along(par)
  zero <- rep(0, length(free))
  steps <- list(eps = 3e-2, d = 3e-2, r = 2)
  around <- function(delta) { p <- par; p[free] <- par[free] + delta; nla(p) }
  # nlminb stops with gradients up to 5e-3 on this objective: Newton steps finish the job.
  for (step in 1:20) {
    gradient <- grad(around, zero, method.args = steps)
    if (max(abs(gradient)) < 1e-8) break
    trial <- par
    trial[free] <- par[free] - solve(hessian(around, zero, method.args = steps), gradient)
    if (!(nla(trial) <= nla(par))) break
    par <- trial
  }
  sd <- exp(par[length(par)])
  hessian_free <- hessian(around, zero, method.args = steps)
  se <- sqrt(diag(solve(hessian_free)))[seq_along(names)]
  list(
    clmm = list(coef = as.list(setNames(par[seq_along(names)], names)),
                se = as.list(setNames(se, names)), sd_participant = sd, loglik = -nla(par)),
    clmm_default = clmm_default
  )
}

item_tests <- function(d) {
  d <- d[!is.na(d$response), ]
  d$opponent <- factor(d$opponent)  # the opponents present, in R's (alphabetical) order
  opponents <- levels(d$opponent)
  k <- length(opponents)
  rated <- tapply(d$opponent, d$participant_id, function(o) length(unique(o)))
  complete <- names(rated)[rated == k]
  paper <- summary(aov(response ~ opponent, data = d))[[1]]
  d$participant_id <- factor(d$participant_id)
  fits_ordinal <- length(unique(d$response)) > 1 && nlevels(d$participant_id) > 1
  ordinal <- if (fits_ordinal) ordinal_fits(d) else list(clmm = NULL, clmm_default = NULL)
  d <- d[d$participant_id %in% complete, ]
  d$participant_id <- factor(d$participant_id)
  n <- nlevels(d$participant_id)

  strata <- summary(aov(response ~ opponent + Error(participant_id / opponent), data = d))
  within <- strata[["Error: participant_id:opponent"]][[1]]
  ss_subjects <- strata[["Error: participant_id"]][[1]][["Sum Sq"]][1]
  ss_effect <- within[["Sum Sq"]][1]
  ss_error <- within[["Sum Sq"]][2]

  wide <- reshape(d[, c("participant_id", "opponent", "response")], idvar = "participant_id",
                  timevar = "opponent", direction = "wide")
  answers <- as.matrix(wide[, paste0("response.", opponents)])
  colnames(answers) <- opponents
  sphericity <- suppressWarnings(summary(  # "HF eps > 1 treated as 1": as documented above
    Anova(lm(answers ~ 1), idata = data.frame(opponent = factor(opponents)),
          idesign = ~opponent, type = "III"),
    multivariate = FALSE
  ))
  univariate <- sphericity$univariate.tests["opponent", ]
  stopifnot(abs(univariate[["F value"]] - within[["F value"]][1]) < 1e-10)
  # With two opponents there is one contrast: sphericity holds trivially and car reports none.
  adjusted <- if (k > 2) sphericity$pval.adjustments["opponent", ] else
    c("GG eps" = 1, "Pr(>F[GG])" = within[["Pr(>F)"]][1], "HF eps" = 1,
      "Pr(>F[HF])" = within[["Pr(>F)"]][1])
  mauchly <- if (k > 2) sphericity$sphericity.tests["opponent", ] else
    c("Test statistic" = NA, "p-value" = NA)

  friedman <- friedman.test(answers)
  pairs <- combn(opponents, 2, simplify = FALSE)
  wilcoxon <- lapply(pairs, function(pair)
    suppressWarnings(wilcox.test(answers[, pair[1]], answers[, pair[2]], paired = TRUE)))
  p_pairs <- sapply(wilcoxon, function(w) w$p.value)
  p_holm <- p.adjust(p_pairs, method = "holm")
  rank_biserial_r <- sapply(pairs, function(pair) {
    x <- answers[, pair[1]]
    y <- answers[, pair[2]]
    if (all(x == y)) return(NA)
    if (has_effectsize) return(effectsize::rank_biserial(x, y, paired = TRUE)$r_rank_biserial)
    n <- sum(x != y)
    2 * unname(suppressWarnings(wilcox.test(x, y, paired = TRUE))$statistic) /
      (n * (n + 1) / 2) - 1
  })
  t_tests <- lapply(pairs, function(pair)
    tryCatch(t.test(answers[, pair[1]], answers[, pair[2]], paired = TRUE),
             error = function(e) NULL))  # "data are essentially constant"
  p_t <- sapply(t_tests, function(t) if (is.null(t)) NA else t$p.value)
  p_t_holm <- p.adjust(p_t, method = "holm")

  list(
    n_participants = n,
    n_excluded = length(rated) - n,
    oneway = list(f = paper[["F value"]][1], df_between = paper$Df[1],
                  df_within = paper$Df[2], p = paper[["Pr(>F)"]][1]),
    rm_anova = list(
      F = within[["F value"]][1], df1 = within$Df[1], df2 = within$Df[2],
      p = within[["Pr(>F)"]][1],
      partial_eta_sq = ss_effect / (ss_effect + ss_error),
      generalized_eta_sq = ss_effect / (ss_effect + ss_subjects + ss_error),
      epsilon_gg = unname(adjusted["GG eps"]), p_gg = unname(adjusted["Pr(>F[GG])"]),
      epsilon_hf = unname(adjusted["HF eps"]), p_hf = unname(adjusted["Pr(>F[HF])"]),
      mauchly_w = unname(mauchly["Test statistic"]), mauchly_p = unname(mauchly["p-value"])
    ),
    friedman = list(chisq = unname(friedman$statistic), df = unname(friedman$parameter),
                    p = friedman$p.value,
                    kendall_w = unname(friedman$statistic) / (n * (k - 1))),
    pairwise = lapply(seq_along(pairs), function(i)
      list(a = pairs[[i]][1], b = pairs[[i]][2], statistic = unname(wilcoxon[[i]]$statistic),
           p = p_pairs[i], p_holm = p_holm[i],
           exact = grepl("exact", wilcoxon[[i]]$method), r = rank_biserial_r[i])),
    paired_t = lapply(seq_along(pairs), function(i) {
      difference <- answers[, pairs[[i]][1]] - answers[, pairs[[i]][2]]
      t <- t_tests[[i]]
      list(a = pairs[[i]][1], b = pairs[[i]][2],
           t = if (is.null(t)) NA else unname(t$statistic), df = n - 1, p = p_t[i],
           p_holm = p_t_holm[i], d_z = mean(difference) / sd(difference),
           mean_difference = mean(difference),
           ci_low = if (is.null(t)) NA else t$conf.int[1],
           ci_high = if (is.null(t)) NA else t$conf.int[2])
    }),
    clmm = ordinal$clmm,
    clmm_default = ordinal$clmm_default
  )
}

# Datasets named on the command line (e.g. Rscript survey_reference.R robot_surveys), or every one.
names_given <- commandArgs(trailingOnly = TRUE)
paths <- if (length(names_given)) file.path(fixture_dir, paste0(names_given, ".csv.gz")) else
  Sys.glob(file.path(fixture_dir, "*_surveys.csv.gz"))
for (path in paths) {
  s <- read.csv(gzfile(path), stringsAsFactors = FALSE)
  s$participant_id <- as.character(s$participant_id)
  items <- unique(s$item)
  tests <- lapply(items, function(item) c(list(item = item), item_tests(s[s$item == item, ])))
  p_items <- p.adjust(sapply(tests, function(t) t$rm_anova$p_gg), method = "holm")
  for (i in seq_along(tests)) tests[[i]]$p_holm_items <- p_items[i]
  # Two opponents (one pair per item): each paired test's p Holm-adjusted across the items.
  if (all(sapply(tests, function(t) length(t$paired_t) == 1))) {
    p_t <- p.adjust(sapply(tests, function(t) t$paired_t[[1]]$p), method = "holm")
    p_w <- p.adjust(sapply(tests, function(t) t$pairwise[[1]]$p), method = "holm")
    for (i in seq_along(tests))
      tests[[i]]$paired_holm_items <- list(paired_t = p_t[i], wilcoxon = p_w[i])
  }
  reference <- list(dataset = basename(path), r_version = R.version.string,
                    car = as.character(packageVersion("car")),
                    rank_biserial = if (has_effectsize)
                      paste("effectsize", packageVersion("effectsize")) else "from V",
                    ordinal = as.character(packageVersion("ordinal")), items = tests)
  out <- sub("\\.csv\\.gz$", ".json", path)
  write(toJSON(reference, auto_unbox = TRUE, digits = NA, pretty = TRUE, na = "null"), out)
  cat("wrote", basename(out), "\n")
}
