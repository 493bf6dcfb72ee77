# Reference numbers for the survey parity tests, from base R (stats) and car (Debian's r-cran-car).
#
# Rerun (from the repository root) after changing the datasets or the tests:
#   .venv/bin/python -m analysis.reference.make_datasets      # writes tests/analysis/fixtures/*.csv.gz
#   Rscript analysis/reference/survey_reference.R              # writes *_surveys.json (seconds)
#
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
#   the item (p.adjust);
# and across items, Holm of the Greenhouse-Geisser p. Also the paper's one-way ANOVA across
# opponents (every answer, as independent groups), kept for comparison.

suppressPackageStartupMessages({
  library(car)
  library(jsonlite)
})

fixture_dir <- "tests/analysis/fixtures"

item_tests <- function(d) {
  d$opponent <- factor(d$opponent)  # the opponents present, in R's (alphabetical) order
  opponents <- levels(d$opponent)
  k <- length(opponents)
  rated <- tapply(d$opponent, d$participant_id, function(o) length(unique(o)))
  complete <- names(rated)[rated == k]
  paper <- summary(aov(response ~ opponent, data = d))[[1]]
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
           exact = grepl("exact", wilcoxon[[i]]$method)))
  )
}

for (path in Sys.glob(file.path(fixture_dir, "*_surveys.csv.gz"))) {
  s <- read.csv(gzfile(path), stringsAsFactors = FALSE)
  s$participant_id <- as.character(s$participant_id)
  items <- unique(s$item)
  tests <- lapply(items, function(item) c(list(item = item), item_tests(s[s$item == item, ])))
  p_items <- p.adjust(sapply(tests, function(t) t$rm_anova$p_gg), method = "holm")
  for (i in seq_along(tests)) tests[[i]]$p_holm_items <- p_items[i]
  reference <- list(dataset = basename(path), r_version = R.version.string,
                    car = as.character(packageVersion("car")), items = tests)
  out <- sub("\\.csv\\.gz$", ".json", path)
  write(toJSON(reference, auto_unbox = TRUE, digits = NA, pretty = TRUE, na = "null"), out)
  cat("wrote", basename(out), "\n")
}
