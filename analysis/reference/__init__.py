"""Reference numbers from R (lme4, emmeans, car) for the parity tests; see glmm_reference.R."""
