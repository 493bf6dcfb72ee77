"""The logic routes call. Each function takes the session (and the time) explicitly."""
