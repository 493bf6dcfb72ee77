# How R reads the formulas analysis.formula and analysis.design must read alike: the fixed terms
# (terms(): labels, order, intercept), the model.matrix column names on a small frame with the
# round export's columns, and lme4's random-effect terms (findbars after expandDoubleVerts).
#
# Rerun from the repository root: Rscript analysis/reference/design_reference.R
# (writes tests/analysis/fixtures/design.json; a second).

suppressPackageStartupMessages({
  library(lme4)
  library(jsonlite)
})

formulas <- c(
  "success ~ opponent * condition + block_order + (1 | participant_id)",
  "success ~ opponent * condition + factor(block_order) + (1 + opponent | participant_id)",
  "success ~ (opponent + condition) * (block_order + round_index) + (1 | participant_id)",
  "success ~ condition:opponent + opponent + (1 | participant_id)",
  "success ~ (opponent + condition + own_objective)^2 - own_objective + (1 | participant_id)",
  "success ~ -1 + opponent + (0 + opponent | participant_id)",
  "success ~ opponent / condition + (1 | participant_id) + (1 | partner_id)",
  "success ~ block_order + opponent:block_order + (1 + block_order || participant_id)",
  "success ~ 0 + block_order + opponent + condition + (1 + opponent || participant_id)",
  "success ~ condition + opponent:condition + (condition | participant_id)",
  "success ~ 0 + opponent:condition + block_order + (1 | participant_id)",
  "success ~ condition * own_objective - condition + (1 + condition + block_order || partner_id)"
)
frame <- data.frame(
  opponent = factor(c("neg_te", "non_te", "pos_te", "neg_te", "pos_te", "non_te")),
  condition = factor(c("collaboration", "competition", "collaboration", "competition",
                       "competition", "collaboration")),
  own_objective = factor(c("meet", "pass", "pass", "meet", "meet", "pass")),
  block_order = c(1, 2, 3, 1, 3, 2), round_index = c(1, 5, 2, 8, 3, 4),
  participant_id = factor(c("A", "A", "B", "B", "C", "C")),
  partner_id = factor(c("B", "C", "A", "C", "A", "B")), success = c(1, 0, 1, 1, 0, 1)
)
cases <- lapply(formulas, function(text) {
  f <- as.formula(text)
  fixed <- terms(nobars(f))
  bars <- findbars(lme4:::expandDoubleVerts(f))
  list(formula = text, terms = as.list(attr(fixed, "term.labels")),
       intercept = attr(fixed, "intercept") == 1,
       columns = as.list(colnames(model.matrix(nobars(f), frame))),
       random = lapply(bars, function(b) list(
         group = deparse1(b[[3]]),
         columns = as.list(colnames(model.matrix(as.formula(paste("~", deparse1(b[[2]]))),
                                                 frame))))))
})
write(toJSON(list(r_version = R.version.string, frame = frame, cases = cases),
             auto_unbox = TRUE, pretty = TRUE, digits = NA),
      "tests/analysis/fixtures/design.json")
cat("wrote design.json\n")
