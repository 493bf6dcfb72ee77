# Times lme4's glmer on one round-level CSV as an analyst would run it (default control, Laplace).
# Usage: Rscript benchmarks/bench_glmm.R FILE.csv.gz REPEATS [FORMULA]
#   -> prints seconds per fit, one a line (FORMULA: the paper's model by default)
suppressPackageStartupMessages(library(lme4))
args <- commandArgs(trailingOnly = TRUE)
f <- as.formula(if (length(args) > 2) args[3] else
  "success ~ opponent * condition + block_order + (1 | participant_id)")
d <- read.csv(gzfile(args[1]))
d$opponent <- factor(d$opponent)
d$condition <- factor(d$condition)
for (i in seq_len(as.integer(args[2]))) {
  elapsed <- system.time(glmer(f, data = d, family = binomial))[["elapsed"]]
  cat(elapsed, "\n")
}
