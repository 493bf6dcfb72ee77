"""The console's report and archive of a study of two opponents (Pos-TE and Neg-TE, as the
paper's in-person study; issue 28): the same analysis code as `corridor analyze report`, so the
page shows tab:human-robot-glmm with the paper's numbers beside, the paired survey tests, and
the archive's command makes the same report again."""

from __future__ import annotations

import io
import os
import shlex
import zipfile

import pytest

from tests.server.conftest import ADMIN, create_study, protocol_content


@pytest.fixture
def two_policies(client, db_url, tmp_path):
    """12 finished participants of a web study with two opponents, 20 rounds each (seeded)."""
    if not db_url.startswith("sqlite"):
        pytest.skip("the seeder writes SQLite")
    from bots.seed import seed_finished_participants

    protocol = protocol_content(tmp_path, blocks={"rounds": 20, "opponents": ["pos_te", "neg_te"]})
    code = create_study(client, protocol)
    seed_finished_participants(db_url, code, 12, seed=5)
    return code


def test_the_console_report_of_two_policies_is_the_papers_and_the_archive_remakes_it(
    client, two_policies, tmp_path
):
    import corridor

    code = two_policies
    page = client.get(f"/api/admin/studies/{code}/report.html", headers=ADMIN)
    assert page.status_code == 200, page.text
    page = page.text
    for section in ("contrast_table", "paper_contrasts", "paper_tests", "survey_paired"):
        assert f'<section id="{section}">' in page, section
    for section in ("survey_repeated", "survey_friedman", "survey_oneway"):
        assert f'<section id="{section}">' not in page, section
    assert '<figure id="fig_cc_human_robot_exp">' in page

    def rows(section):  # the Neg-TE − Pos-TE rows of a table
        part = page[page.index(f'<section id="{section}">') :]
        return part[: part.index("</section>")].count('<td class="label">Neg-TE − Pos-TE</td>')

    assert [rows(s) for s in ("contrast_table", "paper_contrasts", "survey_paired")] == [2, 4, 5]

    r = client.get(f"/api/admin/studies/{code}/archive.zip", headers=ADMIN)
    assert r.status_code == 200
    with zipfile.ZipFile(io.BytesIO(r.content)) as archive:
        archive.extractall(tmp_path)
    root = tmp_path / f"corridor-{code}"
    readme = (root / "README.md").read_text()
    command = next(line.strip() for line in readme.splitlines() if "corridor analyze" in line)
    cwd = os.getcwd()
    os.chdir(root)
    try:
        assert corridor.main(shlex.split(command)[1:]) == 0
    finally:
        os.chdir(cwd)
    again = (root / "report" / "report.html").read_text()
    assert r"\label{tab:human-robot-glmm}" in (root / "report" / "contrast_table.tex").read_text()

    def body(html):  # the numbers, tables and figures, without the page's head and timestamp
        start = html.index("<body")
        return "\n".join(line for line in html[start:].splitlines() if "Generated" not in line)

    assert body(again) == body(page)
