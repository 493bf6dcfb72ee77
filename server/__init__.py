"""The study server: a FastAPI app that runs studies against the shipped opponents (SPEC §3–4)."""
