"""Rendering a :class:`~analysis.pipeline.StudyAnalysis`: text like R prints it, and a report
directory (self-contained HTML, its Markdown twin, the figures as PNG, every table as CSV)."""

from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd

from analysis.figures import success_figure, success_rates, survey_figure, survey_means
from analysis.pipeline import StudyAnalysis

_P_COLUMNS = ("p", "p_tukey")


def _format_table(table: pd.DataFrame) -> pd.DataFrame:
    """Numbers as a reader wants them: 4 decimals, p-values in 3 significant digits."""
    shown = table.copy()
    for name in shown.columns:
        if name in _P_COLUMNS:
            shown[name] = shown[name].map(lambda p: "<1e-16" if p < 1e-16 else f"{p:.3g}")
        elif pd.api.types.is_float_dtype(shown[name]):
            shown[name] = shown[name].map(lambda v: f"{v:.4f}")
    return shown


def _text_table(table: pd.DataFrame) -> str:
    return _format_table(table).to_string(index=False)


def _sections(analysis: StudyAnalysis) -> list[tuple[str, str, pd.DataFrame]]:
    """(file stem, title, table) for every table the report shows."""
    sections = [
        ("fixed_effects", "Fixed effects", analysis.results.fixef_table().rename_axis("term")),
        ("wald_type2", "Type II Wald chi-square tests (car::Anova)", analysis.wald),
        ("likelihood_ratio", "Type II likelihood-ratio tests", analysis.lrt),
        (
            "contrasts",
            "Pairwise contrasts of opponent within condition (log-odds, Tukey-adjusted p)",
            analysis.contrasts,
        ),
        ("success_rates", "Success rate by opponent and condition", success_rates(analysis.rounds)),
    ]
    if analysis.surveys is not None:
        sections += [
            (
                "survey_oneway",
                "Survey: one-way ANOVA per item across opponents",
                analysis.survey_oneway,
            ),
            (
                "survey_repeated",
                "Survey: repeated-measures ANOVA per item (opponent within participant)",
                analysis.survey_repeated,
            ),
            (
                "survey_means",
                "Survey: mean response per item and opponent",
                survey_means(analysis.surveys),
            ),
        ]
    return [
        (stem, title, table.reset_index() if stem == "fixed_effects" else table)
        for stem, title, table in sections
    ]


def glmm_text(analysis: StudyAnalysis) -> str:
    """What `corridor analyze glmm` prints: the model summary, then the tests and contrasts."""
    parts = [analysis.results.summary()]
    for stem, title, table in _sections(analysis)[1:4]:
        del stem
        parts += ["", title + ":", _text_table(table)]
    return "\n".join(parts)


def _markdown_table(table: pd.DataFrame) -> str:
    shown = _format_table(table).astype(str)
    lines = ["| " + " | ".join(shown.columns) + " |", "|" + "---|" * len(shown.columns)]
    lines += ["| " + " | ".join(row) + " |" for row in shown.itertuples(index=False)]
    return "\n".join(lines)


def _png(figure: plt.Figure) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=150)
    plt.close(figure)
    return buffer.getvalue()


def write_report(analysis: StudyAnalysis, out: Path) -> dict[str, Path]:
    """Write the report files into ``out`` and return them by kind."""
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    figures = [
        (
            "fig_cc_us",
            "Success rate by opponent within condition (fig:cc_us): dots are "
            "means over participants, bars 95 % confidence intervals",
            _png(success_figure(success_rates(analysis.rounds))),
        )
    ]
    if analysis.surveys is not None:
        figures.append(
            (
                "fig_survey",
                "Survey results per item and opponent (fig:survey)",
                _png(survey_figure(analysis.surveys)),
            )
        )
    for stem, _, image in figures:
        paths[stem] = out / f"{stem}.png"
        paths[stem].write_bytes(image)
    sections = _sections(analysis)
    for stem, _, table in sections:
        paths[stem] = out / f"{stem}.csv"
        table.to_csv(paths[stem], index=False)
    paths["json"] = out / "glmm.json"
    paths["json"].write_text(json.dumps(analysis.to_json(), indent=2) + "\n")

    summary = analysis.results.summary()
    title = "Corridor study analysis"
    markdown = [f"# {title}", "", "## Model", "", "```", summary, "```"]
    page = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{title}</title>",
        "<style>body{font-family:sans-serif;max-width:60em;margin:auto;padding:1em}"
        "table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #bbb;"
        "padding:0.2em 0.6em;text-align:right}pre{background:#f4f4f4;padding:0.6em}"
        "img{max-width:100%}</style></head><body>",
        f"<h1>{title}</h1>",
        "<h2>Model</h2>",
        f"<pre>{html.escape(summary)}</pre>",
    ]
    for stem, heading, table in sections:
        markdown += [
            "",
            f"## {heading}",
            "",
            _markdown_table(table),
            "",
            f"([{stem}.csv]({stem}.csv))",
        ]
        page += [f"<h2>{html.escape(heading)}</h2>", _format_table(table).to_html(index=False)]
    for stem, caption, image in figures:
        markdown += ["", f"![{caption}]({stem}.png)", "", f"*{caption}*"]
        encoded = base64.b64encode(image).decode("ascii")
        page += [
            f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{encoded}">',
            f"<figcaption>{html.escape(caption)}</figcaption></figure>",
        ]
    page.append("</body></html>")
    paths["markdown"] = out / "report.md"
    paths["markdown"].write_text("\n".join(markdown) + "\n")
    paths["html"] = out / "report.html"
    paths["html"].write_text("\n".join(page) + "\n")
    return paths
