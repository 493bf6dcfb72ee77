"""The JSON form of an analysis: the fields and names other tools (and R users) expect."""

from __future__ import annotations

import json

from tests.analysis.reference import python_analysis, reference


def test_json_names_terms_and_contrasts_as_r_does():
    written = json.loads(json.dumps(python_analysis("paper").to_json()))  # plain JSON types only
    ref = reference("paper")
    for key in ("loglik", "sd_participant", "n_obs", "n_groups", "converged", "warnings"):
        assert key in written
    assert list(written["fixef"]) == list(ref["fixef"])
    assert [set(row) for row in written["anova"]] == [{"term", "chisq", "df", "p"}] * 4
    # each likelihood-ratio row says whether its refits converged
    assert [set(row) for row in written["lrt"]] == [{"term", "chisq", "df", "p", "converged"}] * 4
    assert [(m["opponent"], m["condition"]) for m in written["marginal_means"]] == [
        (m["opponent"], m["condition"]) for m in ref["marginal_means"]
    ]
    assert [(c["condition"], c["contrast"]) for c in written["contrasts"]] == [
        (c["condition"], c["contrast"]) for c in ref["contrasts"]
    ]
