"""Simulated participants that play a study through its HTTP API."""
