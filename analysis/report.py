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
from scipy import special

from analysis.data import DataError, validate_rounds, validate_surveys
from analysis.figures import (
    OPPONENT_LABELS,
    item_label,
    success_figure,
    success_over_rounds,
    success_over_rounds_figure,
    success_rates,
    survey_figure,
    survey_summary,
)
from analysis.formula import DEFAULT_FORMULA
from analysis.methods import (
    methods_paragraph,
    results_paragraph,
    software_note,
    software_versions,
    term_name,
)
from analysis.paper import (
    PaperDesign,
    is_two_opponent,
    paper_contrasts,
    paper_design,
    paper_tests,
)
from analysis.pipeline import StudyAnalysis, analyse
from analysis.survey import ItemTests, is_paired, paired_comparison

STYLESHEET = Path(__file__).with_name("report.css")
#: The label of the paper's table of the human study (`tab:sim-glmm` for the simulated one).
CONTRAST_LABEL = "tab:human-agent-glmm"
#: ... and of its in-person study's, for a design of two opponents.
TWO_OPPONENT_LABEL = "tab:human-robot-glmm"
CONTRAST_CAPTION = (
    "Pairwise contrasts of opponent type within each condition from the GLMM. Estimates are on "
    "the log-odds scale, with Tukey-adjusted 95 % confidence intervals; odds ratios (OR) are "
    "their exponentials. P-values are Tukey-adjusted for multiple comparisons."
)
TWO_OPPONENT_CAPTION = (
    "The contrast of the two opponents within each condition from the GLMM. Estimates are on "
    "the log-odds scale, with 95 % confidence intervals; odds ratios (OR) are their "
    "exponentials. With two opponents each condition has one contrast, so Tukey's adjustment "
    "leaves p as the two-sided z-test's."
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
    #: LaTeX label of the contrast table (None: the paper's for the design,
    #: tab:human-agent-glmm, or tab:human-robot-glmm with two opponents)
    contrast_label: str | None = None
    #: Who got how far (the study's funnel: step, reached, active, abandoned, withdrawn,
    #: finished), when the report is of a study: its enrolments, not only its analysed rounds.
    funnel: pd.DataFrame | None = None
    #: Which agent type each participant plays like (``analysis.types.infer_types``' result),
    #: when the turns were given: the report's types section.
    types: dict | None = None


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
    sample: dict[str, int] = field(default_factory=dict)  # what it was computed from

    @property
    def caption(self) -> str:
        """The title with the sample: "…, 26 participants, 7,800 rounds"."""
        if not self.sample:
            return self.title
        counts = ", ".join(
            f"{n:,} {k.removeprefix('n_').removesuffix('s' if n == 1 else '')}"
            for k, n in self.sample.items()
        )
        return f"{self.title} ({counts})"

    def csv(self) -> pd.DataFrame:
        """The numbers, with the sample as columns where a row does not say it already."""
        data = self.data.copy()
        for column, n in self.sample.items():
            if column not in data.columns:
                data[column] = n
        return data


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
    formula: str = DEFAULT_FORMULA,
) -> Report:
    """Analyse round (and survey) frames in the export format and render the report. Frames
    that cannot be read raise :class:`analysis.data.DataError` naming the problem; data the
    model cannot be fitted to yet (one participant, complete separation) still get a report:
    its descriptive part, and why the model is missing."""
    rounds = validate_rounds(rounds)
    surveys = None if surveys is None or surveys.empty else validate_surveys(surveys)
    analysis = analyse(rounds, surveys, nagq=nagq, formula=formula, describe_if_unfit=True)
    return build_report(analysis, meta)


FUNNEL_COLUMNS = ("step", "reached", "active", "abandoned", "withdrawn", "finished")


def funnel_table(funnel: pd.DataFrame) -> Table:
    """The study's funnel as a table: per step, who reached it and how many stopped there."""
    missing = [c for c in FUNNEL_COLUMNS if c not in funnel.columns]
    if missing:
        raise DataError(
            f"the funnel has no column {', '.join(missing)} ({', '.join(FUNNEL_COLUMNS)})"
        )
    data = funnel[list(FUNNEL_COLUMNS)].reset_index(drop=True)
    cells = [[str(v) for v in row] for row in data.itertuples(index=False)]
    headers = ["Step", "Reached", "Here now", "Abandoned here", "Withdrawn here", "Finished"]
    note = (
        "Every participant who consented, by how far they got: the withdrawn count where they "
        "stopped, their data deleted."
    )
    return Table("funnel", "Participants: who got how far", data, headers, cells, note)


def types_table(result: dict) -> Table:
    """Per agent type, the participants closest to it (analysis/types.py), with the verdict on
    the paper's "typical human ≈ Non-TE" in its note."""
    from analysis.types import findings, method_text, share_rows

    data = pd.DataFrame(share_rows(result))
    cells = [
        [
            row.type,
            str(row.closest_for),
            f"{100 * row.share:.0f} %",
            f"{100 * row.ci95_low:.0f}–{100 * row.ci95_high:.0f} %",
            _number(row.mean_posterior),
        ]
        for row in data.itertuples(index=False)
    ]
    headers = ["Type", "Closest for", "Share", "95 % CI", "Mean posterior"]
    note = " ".join([method_text(result), *findings(result, plain=True)])
    sample = {"participants": len(result["participants"])}
    return Table(
        "types", "Participants by the agent type they play like", data, headers, cells, note,
        sample=sample,
    )  # fmt: skip


def types_figure(result: dict) -> Figure:
    from analysis.types import posterior_figure

    return Figure(
        "fig_types",
        "Each participant's posterior over the agent types (bars, grouped by the closest type) "
        "and how much better than random keys each type fits their moves (dots, nats per move)",
        _png(posterior_figure(result)),
    )


def build_report(analysis: StudyAnalysis, meta: ReportMeta = ReportMeta()) -> Report:
    tables = report_tables(analysis)
    if meta.funnel is not None:
        tables.append(funnel_table(meta.funnel))
    figures = report_figures(analysis)
    if meta.types is not None:
        tables.append(types_table(meta.types))
        figures.append(types_figure(meta.types))
    latex = {}
    if analysis.contrasts is not None and len(analysis.contrasts):
        two = is_two_opponent(analysis.rounds)
        label = meta.contrast_label or (TWO_OPPONENT_LABEL if two else CONTRAST_LABEL)
        latex["contrast_table"] = contrast_latex(analysis.contrasts, label)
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
        table.csv().to_csv(paths[table.stem], index=False)
    contrast = next((t for t in report.tables if t.stem == "contrast_table"), None)
    if contrast is not None:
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
    return f"{OPPONENT_LABELS.get(first, first)} − {OPPONENT_LABELS.get(second, second)}"


def _condition_label(condition) -> str:
    """A condition as a table shows it; "All rounds" where the model has no condition."""
    return condition.capitalize() if isinstance(condition, str) else "All rounds"


def contrast_table(contrasts: pd.DataFrame) -> Table:
    """`tab:human-agent-glmm` / `tab:sim-glmm`: the paper's contrast table, with intervals."""
    data = contrasts.assign(
        condition=contrasts["condition"].map(_condition_label),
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
        _contrast_caption(contrasts),
        labels=2,
    )


def _contrast_caption(contrasts: pd.DataFrame) -> str:
    """The paper's caption; with two opponents, saying that there is nothing to adjust."""
    opponents = {o for pair in contrasts["contrast"] for o in pair.split(" - ")}
    return TWO_OPPONENT_CAPTION if len(opponents) == 2 else CONTRAST_CAPTION


def paper_contrast_table(analysis: StudyAnalysis, design: PaperDesign) -> Table:
    """Our contrasts beside the paper's (its table, as printed) for data of its design: per
    contrast a row of ours and under it the paper's (the CSV: one row, the paper's columns
    beside)."""
    data = paper_contrasts(analysis, design)
    cells = []
    for row in data.itertuples():
        condition, contrast = _condition_label(row.condition), _paper_label(row.contrast)
        printed = design.contrasts[(row.condition, row.contrast)]
        cells += [
            [
                condition,
                contrast,
                "these data",
                _number(row.estimate),
                _number(row.se, 3),
                _number(row.z),
                format_p(row.p_tukey),
                _number(row.odds_ratio),
            ],
            [
                condition,
                contrast,
                "the paper",
                printed["estimate"],
                f"({_number(row.paper_se, 3)})",
                printed["z"],
                printed["p"],
                printed["odds_ratio"],
            ],
        ]
    return Table(
        "paper_contrasts",
        f"These data's contrasts beside the paper's {design.label}, of its "
        f"{design.participants} participants × {design.trials_per_block} trials per policy",
        data,
        ["Condition", "Contrast", "Source", "Estimate (log-odds)", "SE", "z", "p", "OR"],
        cells,
        f"The paper's numbers as it prints them (rounded), from {design.name}; it prints no "
        "SE, so its SE, in brackets, is |estimate / z| from those rounded numbers. Ours are of "
        "the data above, with the paper's model: they agree with the paper's only as far as "
        "these data resemble its participants.",
        labels=3,
    )


def paper_tests_table(analysis: StudyAnalysis, design: PaperDesign) -> Table:
    """Our Type II Wald tests beside the χ² tests the paper's text gives."""
    data = paper_tests(analysis, design)
    cells = [
        [
            term_name(row.term),
            _number(row.chisq, 3),
            str(row.df),
            format_p(row.p),
            design.tests[row.term]["chisq"],
            design.tests[row.term]["p"],
        ]
        for row in data.itertuples()
    ]
    return Table(
        "paper_tests",
        "These data's tests beside the paper's, from its text",
        data,
        ["Term", "χ² (ours, Wald Type II)", "df", "p (ours)", "χ² (paper)", "p (paper)"],
        cells,
        "The paper's text: \"no significant difference between the two opponent types "
        "(χ² = 3.293, p = 0.07), and no significant effect ... for trial order (χ² = 1.827, "
        "p = 0.176)\"; its trial order is read as block order (1 or 2), the model's term.",
    )


def judged_tables(analysis: StudyAnalysis) -> list[Table]:
    """An in-person study's outcomes as judged from the track beside the final ones, and the
    contrasts of the model refitted on the judged outcomes (when any was changed)."""
    judged = analysis.judged
    data = judged.table
    cells = [
        [
            _condition_label(row.condition),
            OPPONENT_LABELS.get(row.opponent, row.opponent),
            f"{row.n_trials:,}",
            f"{row.n_judged:,}",
            f"{row.n_changed:,}",
            _number(row.success_final, 3),
            _number(row.success_judged, 3),
            f"{row.n_gap_too_long:,}",
        ]
        for row in data.itertuples()
    ]
    tables = [
        Table(
            "outcomes_judged",
            "Outcomes as judged from the track and as final (the experimenter's override)",
            data,
            [
                "Condition",
                "Opponent",
                "trials",
                "judged",
                "changed",
                "success (final)",
                "success (judged)",
                "tracker gap too long",
            ],
            cells,
            "The robot server judges each trial's outcome from the tracked positions; the "
            "experimenter may change it (the paper: proxemics can make the system label a trial "
            "differently from what the participant meant). The analysis uses the final outcome; "
            "a trial without a judgement counts as final in the judged column. Tracker gap too "
            "long: trials in which the tracker lost the person for longer than the protocol "
            "allows (kept in the analysis, flagged)."
            + (
                f" No refit on the judged outcomes: {judged.error}."
                if judged.contrasts is None and judged.error
                else ""
            ),
            labels=2,
        )
    ]
    if judged.contrasts is not None:
        final = analysis.contrasts.set_index(["condition", "contrast"])
        rows, shown = [], []
        for row in judged.contrasts.itertuples():
            mine = final.loc[(row.condition, row.contrast)]
            rows.append(
                {
                    "condition": row.condition,
                    "contrast": row.contrast,
                    "estimate_final": mine["estimate"],
                    "estimate_judged": row.estimate,
                    "se_judged": row.se,
                    "z_judged": row.z,
                    "p_judged": row.p_tukey,
                    "odds_ratio_judged": row.odds_ratio,
                }
            )
            for source, values in (("final", mine), ("as judged", row._asdict())):
                shown.append(
                    [
                        _condition_label(row.condition),
                        _paper_label(row.contrast),
                        source,
                        _number(values["estimate"]),
                        _number(values["se"], 3),
                        _number(values["z"]),
                        format_p(values["p_tukey"]),
                        _number(values["odds_ratio"]),
                    ]
                )
        note = (
            f"The same model refitted with the {judged.n_changed:,} changed trials' outcomes as "
            "judged from the track (a sensitivity analysis)."
        )
        if judged.error:
            note += f" Warning: {judged.error}."
        tables.append(
            Table(
                "contrasts_judged",
                "Contrasts with the final outcomes and with the outcomes as judged",
                pd.DataFrame(rows),
                ["Condition", "Contrast", "Outcomes", "Estimate (log-odds)", "SE", "z", "p", "OR"],
                shown,
                note,
                labels=3,
            )
        )
    return tables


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
        rf"\caption{{{_tex(table.note)}}}",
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
        rows = conditions.count(condition)
        lead = rf"\multirow{{{rows}}}{{*}}{{{condition}}}" if first and rows > 1 else ""
        lead = condition if rows == 1 else lead  # one contrast per condition: plain rows
        rule = r" \bottomrule" if i + 1 == len(conditions) else (r" \midrule" if last else "")
        lines.append(" & ".join([lead, *map(cell, cells[1:])]) + r" \\" + rule)
    lines += [r"\end{tabular}", r"\end{table}", ""]
    return "\n".join(lines)


def marginal_means_table(means: pd.DataFrame) -> Table:
    labels = [c for c in ("condition", "opponent") if c in means.columns]
    shown = means.sort_values(labels) if labels else means
    cells = [
        [
            *[
                _condition_label(row.condition)
                if c == "condition"
                else OPPONENT_LABELS.get(row.opponent, row.opponent)
                for c in labels
            ],
            _number(row.prob, 3),
            _number(row.prob_se, 3),
            _interval(row.prob_low, row.prob_high, 3),
            _number(row.emmean, 3),
            _number(row.se, 3),
        ]
        for row in shown.itertuples()
    ]
    by = " | ".join(["~ opponent", "condition"][: len(labels)]) if labels else "~ 1"
    return Table(
        "marginal_means",
        "Estimated marginal means: probability of success per opponent and condition",
        means,
        [
            *(c.capitalize() for c in labels),
            "P(success)",
            "SE",
            "95 % CI",
            "log-odds",
            "SE (log-odds)",
        ],
        cells,
        f'As emmeans(m, {by}, type = "response"): numeric covariates at their mean, other '
        "factors averaged with equal weights; SE by the delta method; the interval computed on "
        "the log-odds scale and back-transformed (so it stays within 0 to 1).",
        labels=len(labels),
    )


def random_effects_table(analysis: StudyAnalysis) -> Table:
    """The random effects as lme4's VarCorr (variance, SD, correlation), each term's first SD
    with its profile interval, and the ICC of a model of random intercepts."""
    r = analysis.results
    data = r.var_corr()
    profile = analysis.profile.set_index(["grp", "var1"])
    icc = r.icc()
    data["profile_low"] = [
        profile.loc[(g, v), "low"] if pd.isna(w) and (g, v) in profile.index else np.nan
        for g, v, w in zip(data["grp"], data["var1"], data["var2"], strict=True)
    ]
    data["profile_high"] = [
        profile.loc[(g, v), "high"] if pd.isna(w) and (g, v) in profile.index else np.nan
        for g, v, w in zip(data["grp"], data["var1"], data["var2"], strict=True)
    ]
    data["icc"] = [
        icc.get(g, np.nan) if pd.isna(w) else np.nan
        for g, w in zip(data["grp"], data["var2"], strict=True)
    ]
    cells = []
    for row in data.itertuples():
        if pd.isna(row.var2):
            cells.append(
                [
                    row.grp,
                    row.var1,
                    _number(row.vcov, 4),
                    _number(row.sdcor, 4),
                    "",
                    _interval(row.profile_low, row.profile_high, 3)
                    if np.isfinite(row.profile_low)
                    else "",
                    _number(row.icc, 3) if np.isfinite(row.icc) else "",
                ]
            )
        else:
            cells.append(
                [
                    row.grp,
                    f"{row.var1} × {row.var2}",
                    _number(row.vcov, 4),
                    "",
                    _number(row.sdcor, 3),
                    "",
                    "",
                ]
            )
    return Table(
        "random_effects",
        "Random effects",
        data,
        ["Group", "Term", "Variance", "SD", "Correlation", "SD 95 % profile CI", "ICC"],
        cells,
        "Log-odds scale, as lme4's VarCorr (a covariance row gives the covariance and the "
        "correlation). The interval of each term's first SD is profile likelihood (as "
        'confint(method = "profile")); the ICC is on the latent scale, the variance over itself '
        "plus the others and π²/3 (shown for a model of random intercepts only).",
        labels=2,
    )


def comparison_table(comparison: pd.DataFrame) -> Table:
    """The nested models of the likelihood-ratio tests, as R's anova() prints each pair."""
    cells = [
        [
            term_name(row.term),
            row.model,
            str(row.npar),
            _number(row.aic, 1),
            _number(row.bic, 1),
            _number(row.loglik, 2),
            _number(row.deviance, 2),
            _number(row.chisq, 2),
            "" if pd.isna(row.df) else str(row.df),
            format_p(row.p) if np.isfinite(row.p) else "",
        ]
        for row in comparison.itertuples()
    ]
    return Table(
        "model_comparison",
        "Model comparison: the nested models of the likelihood-ratio tests",
        comparison,
        ["Term tested", "Model", "npar", "AIC", "BIC", "logLik", "deviance", "χ²", "df", "p"],
        cells,
        "Each pair as anova(smaller, larger) prints it: the model without the term, then the "
        "model with it (both without the terms that contain it); χ² = 2 ΔlogLik on the "
        "difference in parameters.",
        labels=2,
    )


def model_tidy(analysis: StudyAnalysis) -> pd.DataFrame:
    """The fit as broom.mixed's ``tidy(m, conf.int = TRUE)``: a row per fixed effect (Wald
    interval) and per random-effect SD, variance and correlation (``sd__``, ``var__``,
    ``cor__``; profile interval for each term's first SD)."""
    r = analysis.results
    z = float(np.sqrt(2) * special.erfinv(0.95))
    table = r.fixef_table()
    rows = [
        (
            "fixed",
            None,
            name,
            row.estimate,
            row.se,
            row.z,
            row.p,
            row.estimate - z * row.se,
            row.estimate + z * row.se,
        )
        for name, row in table.iterrows()
    ]
    profile = analysis.profile.set_index(["grp", "var1"])
    for row in r.var_corr().itertuples():
        if pd.isna(row.var2):
            low, high = (
                profile.loc[(row.grp, row.var1), ["low", "high"]]
                if (row.grp, row.var1) in profile.index
                else (np.nan, np.nan)
            )
            rows.append(
                (
                    "ran_pars",
                    row.grp,
                    f"sd__{row.var1}",
                    row.sdcor,
                    np.nan,
                    np.nan,
                    np.nan,
                    low,
                    high,
                )
            )
            rows.append(
                (
                    "ran_pars",
                    row.grp,
                    f"var__{row.var1}",
                    row.vcov,
                    np.nan,
                    np.nan,
                    np.nan,
                    low**2,
                    high**2,
                )
            )
        else:
            rows.append(
                (
                    "ran_pars",
                    row.grp,
                    f"cor__{row.var1}.{row.var2}",
                    row.sdcor,
                    np.nan,
                    np.nan,
                    np.nan,
                    np.nan,
                    np.nan,
                )
            )
    columns = [
        "effect",
        "group",
        "term",
        "estimate",
        "std_error",
        "statistic",
        "p_value",
        "conf_low",
        "conf_high",
    ]
    return pd.DataFrame(rows, columns=columns)


def model_glance(analysis: StudyAnalysis) -> pd.DataFrame:
    """The fit's one-row summary, as broom.mixed's ``glance``, with how it converged."""
    r = analysis.results
    return pd.DataFrame(
        [
            {
                "formula": r.model.formula,
                "nobs": r.n_obs,
                "npar": r.n_params,
                "logLik": r.llf,
                "AIC": r.aic,
                "BIC": r.bic,
                "deviance": r.deviance,
                "nagq": r.nagq,
                "converged": r.converged,
                "singular": r.singular,
                "convergence": r.convergence_message,
            }
        ]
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


def survey_paired_table(tests: list[ItemTests]) -> Table:
    """Two opponents: per item the paired t-test and the Wilcoxon signed-rank test of the two
    policies, with their effect sizes (d_z, rank-biserial r) and Holm across the items."""
    data = paired_comparison(tests)
    cells = []
    for row in data.itertuples():
        cells.append(
            [
                item_label(row.item),
                f"{OPPONENT_LABELS.get(row.a, row.a)} − {OPPONENT_LABELS.get(row.b, row.b)}",
                str(row.n_participants),
                str(row.n_excluded),
                _number(row.mean_difference),
                _interval(row.ci_low, row.ci_high),
                _number(row.t),
                str(row.df),
                format_p(row.p_t),
                _number(row.d_z),
                _number(row.v, 1),
                format_p(row.p_wilcoxon),
                _number(row.r),
                (Strong if row.p_t_holm_items < 0.05 else str)(format_p(row.p_t_holm_items)),
                (Strong if row.p_wilcoxon_holm_items < 0.05 else str)(
                    format_p(row.p_wilcoxon_holm_items)
                ),
            ]
        )
    return Table(
        "survey_paired",
        "Survey: the two policies compared per item (paired t-test and Wilcoxon signed-rank test)",
        data,
        [
            "Item",
            "Pair",
            "n",
            "left out",
            "mean diff.",
            "95 % CI",
            "t",
            "df",
            "p (t)",
            "d_z",
            "V",
            "p (Wilcoxon)",
            "r",
            "p (t), Holm (items)",
            "p (Wilcoxon), Holm (items)",
        ],
        cells,
        "Differences are first minus second policy, per participant who rated both on the item "
        '("left out": who rated one only). t.test(paired = TRUE): the mean difference with its '
        "95 % interval, d_z = mean / SD of the differences. wilcox.test(paired = TRUE): V is the "
        "sum of the ranks of the positive differences, zero differences dropped (exact below 50 "
        "pairs without ties, else normal with continuity correction); r is the matched-pairs "
        "rank-biserial correlation. Each test's p is Holm-adjusted across the items. With two "
        "policies an ANOVA or Friedman test would only restate these (F = t²).",
        labels=2,
    )


def survey_text(tests: list[ItemTests]) -> str:
    """What `corridor analyze survey` prints: the tables of tests (with two opponents, the
    paired comparison)."""
    parts = []
    tables = [survey_paired_table(tests)] if is_paired(tests) else survey_test_tables(tests)
    for table in tables:
        shown = pd.DataFrame(table.cells, columns=table.headers)
        parts += [table.title + ":", shown.to_string(index=False)]
        parts += [f"({table.note})", ""] if table.note else [""]
    return "\n".join(parts).rstrip()


def _survey_tables(analysis: StudyAnalysis) -> list[Table]:
    """The survey section: the tests, the answers per item and opponent, the paper's ANOVA (with
    two opponents: the paired comparison and the answers)."""
    summary = survey_summary(analysis.surveys)
    summary_cells = [
        [
            item_label(row.item),
            OPPONENT_LABELS.get(row.opponent, row.opponent),
            str(row.n),
            _number(row.median, 1),
            f"{_number(row.q1, 1)}–{_number(row.q3, 1)}",
            _number(row.mean),
            _interval(row.ci_low, row.ci_high),
        ]
        for row in summary.itertuples()
    ]
    summary_table = Table(
        "survey_summary",
        "Survey: answers per item and opponent",
        summary,
        ["Item", "Opponent", "n", "median", "IQR", "mean", "95 % CI of the mean"],
        summary_cells,
        "Median and interquartile range (quartiles as R's quantile, type 7) of the 1–5 "
        "answers; the mean's t interval is cut at the ends of the scale.",
        labels=2,
    )
    if not analysis.survey:  # one opponent rated: nothing to compare
        return [summary_table]
    if is_paired(analysis.survey):
        return [survey_paired_table(analysis.survey), summary_table]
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
        summary_table,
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


def _success_rates_table(rounds: pd.DataFrame) -> Table:
    rates = success_rates(rounds)
    cells = [
        [
            _condition_label(row.condition),
            OPPONENT_LABELS.get(row.opponent, row.opponent),
            str(row.n_participants),
            f"{row.n_rounds:,}",
            _number(row.success_rate, 3),
            _interval(row.ci_low, row.ci_high, 3),
            _number(row.participant_mean, 3),
            _number(row.participant_sd, 3),
        ]
        for row in rates.itertuples()
    ]
    return Table(
        "success_rates",
        "Success by opponent and condition (descriptive)",
        rates,
        [
            "Condition",
            "Opponent",
            "participants",
            "rounds",
            "success rate",
            "Wilson 95 % CI",
            "participants' mean",
            "SD",
        ],
        cells,
        "Rounds pooled: the share of successes with Wilson's interval, which treats rounds as "
        "independent (too narrow when participants differ; the model's marginal means allow for "
        "them). Participants' mean and SD: of each participant's own success rate.",
        labels=2,
    )


def report_tables(analysis: StudyAnalysis) -> list[Table]:
    """Every table of the report, in page order, each with the sample it was computed from."""
    rounds = analysis.rounds
    sample = {"n_participants": rounds["participant_id"].nunique(), "n_rounds": len(rounds)}
    tables = []
    if analysis.results is not None:
        r = analysis.results
        if len(analysis.contrasts):
            tables.append(contrast_table(analysis.contrasts))
        design = paper_design(analysis)
        if design is not None:
            tables += [paper_contrast_table(analysis, design), paper_tests_table(analysis, design)]
        if len(analysis.marginal_means.columns) > 6:  # by opponent and/or condition
            tables.append(marginal_means_table(analysis.marginal_means))
        tables += [
            random_effects_table(analysis),
            _generic("wald_type2", "Type II Wald chi-square tests (car::Anova)", analysis.wald),
            _generic(
                "likelihood_ratio",
                "Type II likelihood-ratio tests",
                analysis.lrt,
                "Each term: the model without the terms containing it, against that model "
                "without the term too (so main effects are tested without their interaction); "
                "converged says whether both refits converged.",
            ),
            comparison_table(analysis.comparison),
            _generic(
                "fixed_effects",
                "Fixed effects",
                r.fixef_table().rename_axis("term").reset_index(),
            ),
            replace(
                _generic(
                    "contrasts", "Pairwise contrasts as emmeans names them", analysis.contrasts
                ),
                on_page=False,
            ),
            replace(
                _generic("model_tidy", "The fit, tidy (broom.mixed)", model_tidy(analysis)),
                on_page=False,
            ),
            replace(_generic("model_glance", "The fit", model_glance(analysis)), on_page=False),
        ]
    model_sample = dict(sample)
    if analysis.n_dropped:  # the model's tables: the rounds it kept (na.omit)
        kept = analysis.results.model.rounds
        model_sample = {"n_participants": kept["participant_id"].nunique(), "n_rounds": len(kept)}
    for table in tables:
        table.sample = dict(model_sample)
    described = judged_tables(analysis) if analysis.judged is not None else []
    described.append(_success_rates_table(rounds))
    for table in described:
        table.sample = dict(sample)
    tables += described
    if analysis.survey is not None:
        surveys = analysis.surveys
        answers = {"n_participants": surveys["participant_id"].nunique(), "n_answers": len(surveys)}
        for table in _survey_tables(analysis):
            table.sample = dict(answers)
            tables.append(table)
    return tables


def _png(figure: plt.Figure) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=_DPI)
    plt.close(figure)
    return buffer.getvalue()


def report_figures(analysis: StudyAnalysis) -> list[Figure]:
    rounds = analysis.rounds
    people = rounds["participant_id"].nunique()
    sample = f"{people} participant{'' if people == 1 else 's'}, {len(rounds):,} rounds"
    means = analysis.marginal_means
    # the paper's figure of the design: fig:cc_us, or fig:cc_human_robot_exp for two policies
    stem, label = (
        ("fig_cc_human_robot_exp", "fig:cc_human_robot_exp")
        if is_two_opponent(rounds)
        else ("fig_cc_us", "fig:cc_us")
    )
    if means is not None and "opponent" in means.columns:
        cc_us = Figure(
            stem,
            f"Probability of success by opponent within condition ({label}): the model's "
            "marginal means with 95 % confidence intervals (logit scale, back-transformed); grey "
            f"dots are the participants' own success rates ({sample})",
            _png(success_figure(means, rounds)),
        )
    else:
        cc_us = Figure(
            stem,
            f"Success rate by opponent within condition ({label}), rounds pooled with Wilson "
            "95 % intervals (no model estimates: see the note above); grey dots are the "
            f"participants' own success rates ({sample})",
            _png(success_figure(success_rates(rounds), rounds)),
        )
    figures = [
        cc_us,
        Figure(
            "fig_success_over_rounds",
            "Success rate over the rounds of a block, per opponent and condition (the rounds of "
            f"each stretch pooled, bands Wilson 95 % intervals; {sample})",
            _png(success_over_rounds_figure(success_over_rounds(rounds))),
        ),
    ]
    if analysis.surveys is not None:
        surveys = analysis.surveys
        label = "fig:survey_human-robot" if is_two_opponent(surveys) else "fig:survey"
        figures.append(
            Figure(
                "fig_survey",
                f"Survey answers per item and opponent ({label}): the share of each answer, "
                "disagreement to the left of the neutral middle, agreement to the right "
                f"({surveys['participant_id'].nunique()} participants, {len(surveys):,} answers)",
                _png(survey_figure(surveys)),
            )
        )
    return figures


def glmm_text(analysis: StudyAnalysis) -> str:
    """What `corridor analyze glmm` prints: warnings first, the model summary, the random
    effects, the tests, the contrasts and the marginal means."""
    parts = [f"WARNING: {w}" for w in analysis.warnings]
    if parts:
        parts.append("")
    parts.append(analysis.results.summary())
    tables = {t.stem: t for t in report_tables(analysis)}
    stems = (
        "random_effects",
        "wald_type2",
        "likelihood_ratio",
        "model_comparison",
        "contrasts",
        "marginal_means",
    )
    if is_two_opponent(analysis.rounds):  # the paper's two-row table, and its numbers beside
        stems = (*stems, "contrast_table", "paper_contrasts", "paper_tests")
    for stem in (s for s in stems if s in tables):
        table = tables[stem]
        shown = pd.DataFrame(table.cells, columns=table.headers)
        parts += ["", table.caption + ":", shown.to_string(index=False)]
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
    """The page after the text, in order: (heading, tables, figures) per section, each with
    what this analysis has (no model: the descriptive part only)."""
    by_stem = {t.stem: t for t in tables}
    by_figure = {f.stem: f for f in figures}
    modelled = analysis.results is not None
    sections = [
        (
            "Contrasts of opponents (the paper's table)",
            ["contrast_table", "paper_contrasts", "paper_tests"],
            [],
        ),
        ("Outcomes judged from the track", ["outcomes_judged", "contrasts_judged"], []),
        (
            "Marginal means" if modelled else "Success by opponent and condition",
            ["marginal_means"] if modelled else ["success_rates"],
            ["fig_cc_us", "fig_cc_human_robot_exp", "fig_success_over_rounds"],
        ),
        ("Random effects", ["random_effects"], []),
        ("Tests of the model's terms", ["wald_type2", "likelihood_ratio", "model_comparison"], []),
        (
            "Fixed effects and descriptive rates",
            ["fixed_effects", "success_rates"] if modelled else [],
            [],
        ),
        ("Participants", ["funnel"], []),
        ("Which agent does each participant play like?", ["types"], ["fig_types"]),
        (
            "Survey",
            [
                "survey_paired",
                "survey_repeated",
                "survey_friedman",
                "survey_pairwise",
                "survey_summary",
                "survey_oneway",
            ],
            ["fig_survey"],
        ),
    ]
    shown = []
    for heading, stems, stems_f in sections:
        part = (
            [by_stem[s] for s in stems if s in by_stem],
            [by_figure[s] for s in stems_f if s in by_figure],
        )
        if part[0] or part[1]:
            shown.append((heading, *part))
    return shown


def _missing_model(analysis: StudyAnalysis) -> str | None:
    if analysis.model_error is None:
        return None
    return (
        f"No model yet: {analysis.formula} cannot be fitted to these data ("
        f"{analysis.model_error}). The report shows the descriptive part only; the model, its "
        "tests and contrasts appear once the data allow it."
    )


def _markdown(analysis, meta, tables, figures) -> str:
    lines = [f"# {meta.title}", ""]
    notes = [*(f"**Warning:** {w}" for w in analysis.warnings)]
    if analysis.model_error:
        notes.append(f"**{_missing_model(analysis)}**")
    for note in notes:
        lines += [f"> {note}", ">"]
    if notes:
        lines[-1] = ""
    lines += ["## Methods", "", methods_paragraph(analysis), ""]
    if analysis.results is not None:
        lines += [f"¹ {software_note()}", ""]
    text = results_paragraph(analysis)
    if text:
        lines += ["## Results", "", text, ""]
    if analysis.results is not None:
        lines += ["## Model", "", "```", analysis.results.summary(), "```", ""]
    for heading, section_tables, section_figures in _sections(analysis, tables, figures):
        lines += [f"## {heading}", ""]
        for table in section_tables:
            lines += [f"### {table.caption}", "", _markdown_table(table), ""]
            if table.note:
                lines += [f"*{table.note}*", ""]
            lines += [f"([{table.stem}.csv]({table.stem}.csv))", ""]
        for figure in section_figures:
            lines += [f"![{figure.caption}]({figure.stem}.png)", "", f"*{figure.caption}*", ""]
    others = [t for t in tables if not t.on_page]
    if others:
        lines += [
            "More tables, as CSV: " + ", ".join(f"[{t.stem}.csv]({t.stem}.csv)" for t in others),
            "",
        ]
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
        f'<section id="{table.stem}"><h3>{html.escape(table.caption)}</h3><div class="scroll">'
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
    notes = [f"<strong>Warning:</strong> {html.escape(w)}" for w in analysis.warnings]
    if analysis.model_error:
        notes.append(f"<strong>{html.escape(_missing_model(analysis))}</strong>")
    if notes:
        page.append('<div class="warnings" role="alert">')
        page += [f"<p>{note}</p>" for note in notes]
        page.append("</div>")
    page.append('<section id="methods"><h2>Methods</h2>')
    page += [f"<p>{html.escape(p)}</p>" for p in methods_paragraph(analysis).split("\n\n")]
    if analysis.results is not None:
        page.append(f'<p class="note" id="software">¹ {html.escape(software_note())}</p>')
    page.append("</section>")
    text = results_paragraph(analysis)
    if text:
        page.append('<section id="results"><h2>Results</h2>')
        page += [f"<p>{html.escape(p)}</p>" for p in text.split("\n\n")]
        page.append("</section>")
    if analysis.results is not None:
        page.append(
            f'<section id="model"><h2>Model</h2><pre>{html.escape(analysis.results.summary())}'
            "</pre></section>"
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
