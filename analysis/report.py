"""Rendering an analysis: text as R prints it, and the report an analyst can submit (HTML and its
Markdown twin, the paper's tables as Markdown, CSV and LaTeX, the figures as PNG).

:func:`render_report` is the library call (the study server renders a live study with it):
frames in, a :class:`Report` with the HTML and Markdown text out, nothing written. The HTML holds
its figures as data: PNGs; its CSS is inlined, or, for a page served under a Content-Security-
Policy without ``'unsafe-inline'``, linked from ``ReportMeta.stylesheet_url`` (serve
:func:`stylesheet` there). The page has no inline style attribute and no script either way.
:func:`write_report` writes a rendered report into a directory (what `corridor analyze report`
does).
"""

from __future__ import annotations

import base64
import hashlib
import html
import io
import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from analysis.data import validate_rounds, validate_surveys
from analysis.figures import (
    OPPONENT_LABELS,
    item_label,
    success_figure,
    success_over_rounds,
    success_over_rounds_figure,
    success_rates,
    survey_figure,
    survey_means,
)
from analysis.methods import methods_paragraph, software_versions
from analysis.pipeline import StudyAnalysis, analyse
from analysis.survey import ItemTests

STYLESHEET = Path(__file__).with_name("report.css")
#: The label of the paper's table of the human study (`tab:sim-glmm` for the simulated one).
CONTRAST_LABEL = "tab:human-agent-glmm"
CONTRAST_CAPTION = (
    "Pairwise contrasts of opponent type within each condition from the GLMM. Estimates are on "
    "the log-odds scale, with Tukey-adjusted 95 % confidence intervals; odds ratios (OR) are "
    "their exponentials. P-values are Tukey-adjusted for multiple comparisons."
)
_DPI = 120


def stylesheet() -> str:
    """The report's CSS, for the caller that links it (``ReportMeta.stylesheet_url``)."""
    return STYLESHEET.read_text()


def frame_sha256(frame: pd.DataFrame) -> str:
    """A content hash of a data frame (its CSV text), for inputs that are not files."""
    return hashlib.sha256(frame.to_csv(index=False).encode()).hexdigest()


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@dataclass(frozen=True)
class ReportMeta:
    """What the report says about where it came from (its reproducibility footer)."""

    title: str = "Corridor study analysis"
    command: str | None = None  # the command that produced it
    inputs: dict[str, str] = field(default_factory=dict)  # input name -> sha256
    generated_at: str | None = None  # when (the data's "as of", for a live study)
    stylesheet_url: str | None = None  # link this CSS instead of inlining it
    contrast_label: str = CONTRAST_LABEL  # LaTeX label of the contrast table


class Strong(str):
    """A table cell to emphasise (the paper bolds p < .05 and its odds ratio)."""


@dataclass
class Table:
    stem: str  # file name (CSV, and .md/.tex for the paper's tables)
    title: str
    data: pd.DataFrame  # full-precision numbers (the CSV)
    headers: list[str]
    cells: list[list[str]]  # what the page shows
    note: str | None = None
    labels: int = 1  # leading columns that hold names, not numbers (aligned left)
    on_page: bool = True  # False: a CSV only (the same numbers are on the page in another form)


@dataclass
class Figure:
    stem: str
    caption: str
    png: bytes


@dataclass
class Report:
    analysis: StudyAnalysis
    meta: ReportMeta
    html: str
    markdown: str
    tables: list[Table]
    figures: list[Figure]
    latex: dict[str, str]  # stem -> LaTeX table


def render_report(
    rounds: pd.DataFrame,
    surveys: pd.DataFrame | None = None,
    meta: ReportMeta = ReportMeta(),
    nagq: int = 1,
) -> Report:
    """Analyse round (and survey) frames in the export format and render the report. Raises
    :class:`analysis.data.DataError` naming any problem in the data."""
    rounds = validate_rounds(rounds)
    surveys = None if surveys is None or surveys.empty else validate_surveys(surveys)
    return build_report(analyse(rounds, surveys, nagq=nagq), meta)


def build_report(analysis: StudyAnalysis, meta: ReportMeta = ReportMeta()) -> Report:
    tables = report_tables(analysis)
    figures = report_figures(analysis)
    latex = {"contrast_table": contrast_latex(analysis.contrasts, meta.contrast_label)}
    return Report(
        analysis=analysis,
        meta=meta,
        html=_html(analysis, meta, tables, figures),
        markdown=_markdown(analysis, meta, tables, figures),
        tables=tables,
        figures=figures,
        latex=latex,
    )


def write_report(report: Report, out: Path) -> dict[str, Path]:
    """Write the report, its figures, every table (CSV; the paper's also Markdown and LaTeX) and
    the analysis as JSON into ``out``; return the paths by kind."""
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    for figure in report.figures:
        paths[figure.stem] = out / f"{figure.stem}.png"
        paths[figure.stem].write_bytes(figure.png)
    for table in report.tables:
        paths[table.stem] = out / f"{table.stem}.csv"
        table.data.to_csv(paths[table.stem], index=False)
    contrast = next(t for t in report.tables if t.stem == "contrast_table")
    paths["contrast_table_md"] = out / "contrast_table.md"
    paths["contrast_table_md"].write_text(_markdown_table(contrast) + "\n")
    for stem, text in report.latex.items():
        paths[f"{stem}_tex"] = out / f"{stem}.tex"
        paths[f"{stem}_tex"].write_text(text)
    paths["json"] = out / "analysis.json"
    paths["json"].write_text(json.dumps(report.analysis.to_json(), indent=2) + "\n")
    paths["markdown"] = out / "report.md"
    paths["markdown"].write_text(report.markdown)
    paths["html"] = out / "report.html"
    paths["html"].write_text(report.html)
    return paths


# --- numbers as a reader wants them -------------------------------------------------------------


def format_p(p: float) -> str:
    """As emmeans prints p: four decimals, "<.0001" below."""
    if p is None or not np.isfinite(p):
        return "–"
    return "<.0001" if p < 0.0001 else f"{p:.4f}"


def _number(value: float, digits: int = 2) -> str:
    if value is None or not np.isfinite(value):
        return "–"
    return f"{value:.{digits}f}"


def _interval(low: float, high: float, digits: int = 2) -> str:
    return f"[{_number(low, digits)}, {_number(high, digits)}]"


def _is_p(column: str) -> bool:
    return column == "p" or column.startswith("p_") or column.endswith("_p")


def _generic(stem: str, title: str, data: pd.DataFrame, note: str | None = None) -> Table:
    """A table shown as it is stored: p-values as emmeans prints them, other floats 4 decimals;
    the leading text columns are its labels."""
    cells = []
    for row in data.itertuples(index=False):
        shown = []
        for column, value in zip(data.columns, row, strict=True):
            if isinstance(value, bool | np.bool_):
                shown.append("yes" if value else "NO")
            elif _is_p(column):
                shown.append(format_p(value))
            elif isinstance(value, float | np.floating):
                shown.append(_number(value, 4))
            else:
                shown.append(str(value))
        cells.append(shown)
    labels = next(
        (i for i, c in enumerate(data.columns) if pd.api.types.is_numeric_dtype(data[c])),
        len(data.columns),
    )
    return Table(stem, title, data, list(data.columns), cells, note, labels)


# --- the tables ---------------------------------------------------------------------------------


def _paper_label(contrast: str) -> str:
    first, second = contrast.split(" - ")
    return f"{OPPONENT_LABELS[first]} − {OPPONENT_LABELS[second]}"


def contrast_table(contrasts: pd.DataFrame) -> Table:
    """`tab:human-agent-glmm` / `tab:sim-glmm`: the paper's contrast table, with intervals."""
    data = contrasts.assign(
        condition=contrasts["condition"].str.capitalize(),
        contrast=contrasts["contrast"].map(_paper_label),
    )
    cells = []
    for row in data.itertuples():
        emphasis = Strong if row.p_tukey < 0.05 else str
        cells.append(
            [
                row.condition,
                row.contrast,
                _number(row.estimate),
                _interval(row.ci_low, row.ci_high),
                _number(row.se),
                _number(row.z),
                emphasis(format_p(row.p_tukey)),
                emphasis(_number(row.odds_ratio)),
                _interval(row.or_low, row.or_high),
            ]
        )
    headers = [
        "Condition",
        "Contrast",
        "Estimate (log-odds)",
        "95 % CI",
        "SE",
        "z",
        "p (Tukey)",
        "Odds ratio (OR)",
        "OR 95 % CI",
    ]
    return Table(
        "contrast_table",
        "Pairwise contrasts of opponent within condition",
        data,
        headers,
        cells,
        CONTRAST_CAPTION,
        labels=2,
    )


def _tex(text: str) -> str:
    return text.replace(" %", r"\,\%").replace("−", "$-$").replace("<", "$<$")


def contrast_latex(contrasts: pd.DataFrame, label: str = CONTRAST_LABEL) -> str:
    """The contrast table as the paper typesets it (booktabs, multirow; p < .05 in bold)."""
    table = contrast_table(contrasts)

    def cell(text: str) -> str:
        return rf"\textbf{{{_tex(text)}}}" if isinstance(text, Strong) else _tex(text)

    lines = [
        r"% Needs \usepackage{booktabs} and \usepackage{multirow}.",
        r"\begin{table}[ht]",
        r"\centering",
        rf"\caption{{{_tex(CONTRAST_CAPTION)}}}",
        rf"\label{{{label}}}",
        r"\begin{tabular}{" + "c" * len(table.headers) + "}",
        r"\toprule",
        " & ".join(map(_tex, table.headers)) + r" \\ \midrule",
    ]
    conditions = table.data["condition"].tolist()
    for i, cells in enumerate(table.cells):
        condition = conditions[i]
        first = i == 0 or conditions[i - 1] != condition
        last = i + 1 == len(conditions) or conditions[i + 1] != condition
        lead = rf"\multirow{{{conditions.count(condition)}}}{{*}}{{{condition}}}" if first else ""
        rule = r" \bottomrule" if i + 1 == len(conditions) else (r" \midrule" if last else "")
        lines.append(" & ".join([lead, *map(cell, cells[1:])]) + r" \\" + rule)
    lines += [r"\end{tabular}", r"\end{table}", ""]
    return "\n".join(lines)


def marginal_means_table(means: pd.DataFrame) -> Table:
    cells = [
        [
            row.condition.capitalize(),
            OPPONENT_LABELS[row.opponent],
            _number(row.prob, 3),
            _number(row.prob_se, 3),
            _interval(row.prob_low, row.prob_high, 3),
            _number(row.emmean, 3),
            _number(row.se, 3),
        ]
        for row in means.sort_values(["condition", "opponent"]).itertuples()
    ]
    return Table(
        "marginal_means",
        "Estimated marginal means: probability of success per opponent and condition",
        means,
        ["Condition", "Opponent", "P(success)", "SE", "95 % CI", "log-odds", "SE (log-odds)"],
        cells,
        'As emmeans(m, ~ opponent | condition, type = "response"): block order at its mean; '
        "SE by the delta method; the interval computed on the log-odds scale and back-transformed.",
        labels=2,
    )


def survey_test_tables(tests: list[ItemTests]) -> list[Table]:
    """The within-subject tests: RM-ANOVA with sphericity, Friedman, pairwise Wilcoxon."""
    rm = pd.DataFrame(
        [
            {
                "item": t.item,
                "n_participants": t.n_participants,
                "n_excluded": t.n_excluded,
                **vars(t.rm_anova),
                "p_holm_items": t.p_holm_items,
            }
            for t in tests
        ]
    )
    rm_cells = [
        [
            item_label(t.item),
            str(t.n_participants),
            str(t.n_excluded),
            f"{t.rm_anova.df1}, {t.rm_anova.df2}",
            _number(t.rm_anova.F),
            format_p(t.rm_anova.p),
            _number(t.rm_anova.generalized_eta_sq, 3),
            _number(t.rm_anova.mauchly_w, 3),
            format_p(t.rm_anova.mauchly_p),
            _number(t.rm_anova.epsilon_gg, 3),
            format_p(t.rm_anova.p_gg),
            _number(t.rm_anova.epsilon_hf, 3),
            format_p(t.rm_anova.p_hf),
            (Strong if t.p_holm_items < 0.05 else str)(format_p(t.p_holm_items)),
        ]
        for t in tests
    ]
    friedman = pd.DataFrame(
        [{"item": t.item, "n_participants": t.n_participants, **vars(t.friedman)} for t in tests]
    )
    friedman_cells = [
        [
            item_label(t.item),
            str(t.n_participants),
            str(t.friedman.df),
            _number(t.friedman.chisq),
            format_p(t.friedman.p),
            _number(t.friedman.kendall_w, 3),
        ]
        for t in tests
    ]
    pairs = [(t.item, pair) for t in tests for pair in t.pairwise]
    pairwise = pd.DataFrame([{"item": item, **vars(pair)} for item, pair in pairs])
    pairwise_cells = [
        [
            item_label(item),
            f"{OPPONENT_LABELS[pair.a]} − {OPPONENT_LABELS[pair.b]}",
            _number(pair.statistic, 1),
            format_p(pair.p),
            (Strong if pair.p_holm < 0.05 else str)(format_p(pair.p_holm)),
            "exact" if pair.exact else "normal, continuity-corrected",
        ]
        for item, pair in pairs
    ]
    return [
        Table(
            "survey_repeated",
            "Survey: repeated-measures ANOVA per item (opponent within "
            "participant), with sphericity corrections",
            rm,
            [
                "Item",
                "n",
                "left out",
                "df",
                "F",
                "p",
                "η²G",
                "Mauchly W",
                "Mauchly p",
                "ε GG",
                "p GG",
                "ε HF",
                "p HF",
                "p GG, Holm (items)",
            ],
            rm_cells,
            "Participants who did not rate every opponent on an item are left out of it "
            '("left out"). η²G is generalised eta squared. Huynh–Feldt ε is shown uncapped '
            "(as car reports it); its p uses min(1, ε).",
        ),
        Table(
            "survey_friedman",
            "Survey: Friedman test per item (ordinal reading)",
            friedman,
            ["Item", "n", "df", "χ²", "p", "Kendall's W"],
            friedman_cells,
        ),
        Table(
            "survey_pairwise",
            "Survey: pairwise Wilcoxon signed-rank tests between opponents (Holm within item)",
            pairwise,
            ["Item", "Pair", "V", "p", "p (Holm)", "method"],
            pairwise_cells,
            "V is the sum of the ranks of the positive differences (first minus second), as "
            "R's wilcox.test reports it; zero differences are dropped.",
            labels=2,
        ),
    ]


def survey_text(tests: list[ItemTests]) -> str:
    """What `corridor analyze survey` prints: the three tables of tests."""
    parts = []
    for table in survey_test_tables(tests):
        shown = pd.DataFrame(table.cells, columns=table.headers)
        parts += [table.title + ":", shown.to_string(index=False)]
        parts += [f"({table.note})", ""] if table.note else [""]
    return "\n".join(parts).rstrip()


def _survey_tables(analysis: StudyAnalysis) -> list[Table]:
    """The survey section: the tests, the means per item and opponent, the paper's ANOVA."""
    means = survey_means(analysis.surveys)
    means_cells = [
        [
            item_label(row.item),
            OPPONENT_LABELS[row.opponent],
            str(row.n),
            _number(row.mean),
            _interval(row.ci_low, row.ci_high),
        ]
        for row in means.itertuples()
    ]
    oneway = analysis.survey_oneway
    oneway_cells = [
        [
            item_label(row.item),
            f"{row.df_between}, {row.df_within}",
            _number(row.f),
            format_p(row.p),
        ]
        for row in oneway.itertuples()
    ]
    return [
        *survey_test_tables(analysis.survey),
        Table(
            "survey_means",
            "Survey: mean response per item and opponent",
            means,
            ["Item", "Opponent", "n", "mean", "95 % CI"],
            means_cells,
            labels=2,
        ),
        Table(
            "survey_oneway",
            "Survey: the paper's one-way ANOVA across opponents (for comparison only)",
            oneway,
            ["Item", "df", "F", "p"],
            oneway_cells,
            "Treats every answer as independent, so its error df are those of independent "
            "groups; the repeated-measures ANOVA above is the test to report.",
        ),
    ]


def report_tables(analysis: StudyAnalysis) -> list[Table]:
    """Every table of the report, in page order."""
    tables = [
        contrast_table(analysis.contrasts),
        marginal_means_table(analysis.marginal_means),
        _generic("wald_type2", "Type II Wald chi-square tests (car::Anova)", analysis.wald),
        _generic(
            "likelihood_ratio",
            "Type II likelihood-ratio tests",
            analysis.lrt,
            "Each term: the model without the terms containing it, against that model without "
            "the term too; converged says whether both refits converged.",
        ),
        _generic(
            "fixed_effects",
            "Fixed effects",
            analysis.results.fixef_table().rename_axis("term").reset_index(),
        ),
        replace(
            _generic("contrasts", "Pairwise contrasts as emmeans names them", analysis.contrasts),
            on_page=False,
        ),
        _generic(
            "success_rates",
            "Success rate by opponent and condition",
            success_rates(analysis.rounds),
        ),
    ]
    if analysis.survey is not None:
        tables += _survey_tables(analysis)
    return tables


def _png(figure: plt.Figure) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=_DPI)
    plt.close(figure)
    return buffer.getvalue()


def report_figures(analysis: StudyAnalysis) -> list[Figure]:
    figures = [
        Figure(
            "fig_cc_us",
            "Success rate by opponent within condition (fig:cc_us): dots are means over "
            "participants, bars 95 % confidence intervals",
            _png(success_figure(success_rates(analysis.rounds))),
        ),
        Figure(
            "fig_success_over_rounds",
            "Success rate over the rounds of a block, per opponent and condition (means over "
            "participants of each stretch of rounds, bands 95 % confidence intervals)",
            _png(success_over_rounds_figure(success_over_rounds(analysis.rounds))),
        ),
    ]
    if analysis.surveys is not None:
        figures.append(
            Figure(
                "fig_survey",
                "Survey results per item and opponent (fig:survey), means marked",
                _png(survey_figure(analysis.surveys)),
            )
        )
    return figures


def glmm_text(analysis: StudyAnalysis) -> str:
    """What `corridor analyze glmm` prints: warnings first, the model summary, the tests, the
    contrasts and the marginal means."""
    parts = [f"WARNING: {w}" for w in analysis.warnings]
    if parts:
        parts.append("")
    parts.append(analysis.results.summary())
    tables = {t.stem: t for t in report_tables(analysis)}
    for stem in ("wald_type2", "likelihood_ratio", "contrasts", "marginal_means"):
        table = tables[stem]
        shown = pd.DataFrame(table.cells, columns=table.headers)
        parts += ["", table.title + ":", shown.to_string(index=False)]
    return "\n".join(parts)


# --- Markdown -----------------------------------------------------------------------------------


def _md(cell: str) -> str:
    text = cell.replace("|", r"\|")
    return f"**{text}**" if isinstance(cell, Strong) else text


def _markdown_table(table: Table) -> str:
    lines = ["| " + " | ".join(table.headers) + " |", "|" + "---|" * len(table.headers)]
    lines += ["| " + " | ".join(_md(c) for c in row) + " |" for row in table.cells]
    return "\n".join(lines)


def _footer_items(meta: ReportMeta) -> list[tuple[str, str]]:
    items = []
    if meta.generated_at:
        items.append(("Generated", meta.generated_at))
    if meta.command:
        items.append(("Command", meta.command))
    items += [(f"Input {name}", f"sha256 {digest}") for name, digest in meta.inputs.items()]
    versions = ", ".join(f"{k} {v}" for k, v in software_versions().items())
    items.append(("Software", versions))
    return items


def _sections(analysis: StudyAnalysis, tables: list[Table], figures: list[Figure]):
    """The page, in order: (heading, tables, figures) per section."""
    by_stem = {t.stem: t for t in tables}
    by_figure = {f.stem: f for f in figures}
    sections = [
        ("Contrasts of opponents (the paper's table)", ["contrast_table"], []),
        ("Marginal means", ["marginal_means"], ["fig_cc_us", "fig_success_over_rounds"]),
        ("Tests of the model's terms", ["wald_type2", "likelihood_ratio"], []),
        ("Fixed effects and descriptive rates", ["fixed_effects", "success_rates"], []),
    ]
    if analysis.survey is not None:
        sections.append(
            (
                "Survey",
                [
                    "survey_repeated",
                    "survey_friedman",
                    "survey_pairwise",
                    "survey_means",
                    "survey_oneway",
                ],
                ["fig_survey"],
            )
        )
    return [
        (heading, [by_stem[s] for s in stems], [by_figure[s] for s in stems_f])
        for heading, stems, stems_f in sections
    ]


def _markdown(analysis, meta, tables, figures) -> str:
    lines = [f"# {meta.title}", ""]
    for warning in analysis.warnings:
        lines += [f"> **Warning:** {warning}", ">"]
    if analysis.warnings:
        lines[-1] = ""
    lines += ["## Methods", "", methods_paragraph(analysis), ""]
    lines += ["## Model", "", "```", analysis.results.summary(), "```", ""]
    for heading, section_tables, section_figures in _sections(analysis, tables, figures):
        lines += [f"## {heading}", ""]
        for table in section_tables:
            lines += [f"### {table.title}", "", _markdown_table(table), ""]
            if table.note:
                lines += [f"*{table.note}*", ""]
            lines += [f"([{table.stem}.csv]({table.stem}.csv))", ""]
        for figure in section_figures:
            lines += [f"![{figure.caption}]({figure.stem}.png)", "", f"*{figure.caption}*", ""]
    lines += ["## Reproducibility", ""]
    lines += [f"- {name}: `{value}`" for name, value in _footer_items(meta)]
    return "\n".join(lines) + "\n"


# --- HTML ---------------------------------------------------------------------------------------


def _html_cell(cell: str, tag: str, label: bool) -> str:
    text = html.escape(cell)
    if isinstance(cell, Strong):
        text = f"<strong>{text}</strong>"
    return f'<{tag} class="label">{text}</{tag}>' if label else f"<{tag}>{text}</{tag}>"


def _html_row(cells: list[str], tag: str, labels: int) -> str:
    return "<tr>" + "".join(_html_cell(c, tag, i < labels) for i, c in enumerate(cells)) + "</tr>"


def _html_table(table: Table) -> str:
    head = _html_row(table.headers, "th", table.labels)
    body = "".join(_html_row(row, "td", table.labels) for row in table.cells)
    note = f'<p class="note">{html.escape(table.note)}</p>' if table.note else ""
    return (
        f'<section id="{table.stem}"><h3>{html.escape(table.title)}</h3><div class="scroll">'
        f"<table><thead>{head}</thead><tbody>{body}</tbody></table></div>{note}</section>"
    )


def _html(analysis, meta, tables, figures) -> str:
    title = html.escape(meta.title)
    style = (
        f'<link rel="stylesheet" href="{html.escape(meta.stylesheet_url)}">'
        if meta.stylesheet_url
        else f"<style>{stylesheet()}</style>"
    )
    page = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{title}</title>",
        style,
        "</head><body><main>",
        f"<h1>{title}</h1>",
    ]
    if analysis.warnings:
        page.append('<div class="warnings" role="alert">')
        page += [f"<p><strong>Warning:</strong> {html.escape(w)}</p>" for w in analysis.warnings]
        page.append("</div>")
    page.append('<section id="methods"><h2>Methods</h2>')
    page += [f"<p>{html.escape(p)}</p>" for p in methods_paragraph(analysis).split("\n\n")]
    page.append("</section>")
    page.append(
        f'<section id="model"><h2>Model</h2><pre>{html.escape(analysis.results.summary())}</pre>'
        "</section>"
    )
    for heading, section_tables, section_figures in _sections(analysis, tables, figures):
        page.append(f"<section><h2>{html.escape(heading)}</h2>")
        page += [_html_table(t) for t in section_tables]
        for figure in section_figures:
            encoded = base64.b64encode(figure.png).decode("ascii")
            caption = html.escape(figure.caption)
            page.append(
                f'<figure id="{figure.stem}"><img alt="{caption}" '
                f'src="data:image/png;base64,{encoded}"><figcaption>{caption}</figcaption></figure>'
            )
        page.append("</section>")
    page.append('<footer id="reproducibility"><h2>Reproducibility</h2><dl>')
    for name, value in _footer_items(meta):
        page.append(f"<dt>{html.escape(name)}</dt><dd><code>{html.escape(value)}</code></dd>")
    page += ["</dl></footer>", "</main></body></html>", ""]
    return "\n".join(page)
