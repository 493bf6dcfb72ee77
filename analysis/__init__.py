"""Analysis of corridor studies: the paper's binomial GLMM, contrasts, ANOVAs, figures, reports."""
