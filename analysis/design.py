"""Model matrices as R's ``model.matrix`` makes them, with its names: treatment contrasts for a
factor whose margin is in the model (``opponentnon_te``), indicator columns for one whose margin is
not (``0 + opponent`` gives ``opponentneg_te`` too), interactions as products with the first
variable varying fastest (``opponentnon_te:conditioncompetition``), ``assign`` naming each
column's term. A :class:`Design` learns the factor levels from the data once, so the same coding
applies to other frames (the emmeans reference grid, the cells of a fit)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from analysis.data import DataError
from analysis.formula import Terms, column_of, is_factor


def factor_levels(values: pd.Series) -> tuple:
    """R's ``factor()`` levels: the categories present (in their order) or the sorted values."""
    if isinstance(values.dtype, pd.CategoricalDtype):
        present = set(values.unique())
        return tuple(c for c in values.cat.categories if c in present)
    return tuple(sorted(values.unique()))


def _level_name(level) -> str:
    if isinstance(level, float | np.floating) and float(level).is_integer():
        return str(int(level))
    return str(level)


@dataclass(frozen=True)
class Design:
    terms: Terms
    levels: dict[str, tuple]  # factor variable -> its levels
    names: tuple[str, ...]
    assign: tuple[int, ...]  # 0 for the intercept, i for the i-th term
    # per term, per variable: None for a number, else the levels it is coded by (all, or all but
    # the first for treatment contrasts)
    coding: tuple[tuple[tuple | None, ...], ...]

    @classmethod
    def learn(cls, terms: Terms, frame: pd.DataFrame) -> Design:
        variables = dict.fromkeys(v for t in terms.terms for v in t.variables)
        levels = {v: factor_levels(frame[column_of(v)]) for v in variables if is_factor(v)}
        for variable, present in levels.items():
            if len(present) < 2:
                raise DataError(
                    f"the rounds hold one {variable} level only ({present[0]}); a model term "
                    "needs two or more: leave it out of the formula"
                )
        indicators = cls._indicator_coded(terms, levels)
        names = ["(Intercept)"] if terms.intercept else []
        assign = [0] if terms.intercept else []
        coding = []
        for index, term in enumerate(terms.terms, start=1):
            codes = []
            for variable in term.variables:
                if variable not in levels:
                    codes.append(None)
                else:
                    full = (index - 1, variable) in indicators
                    codes.append(levels[variable] if full else levels[variable][1:])
            column_names = [""]
            for variable, code in zip(term.variables, codes, strict=True):
                parts = [variable] if code is None else [variable + _level_name(c) for c in code]
                # the first variable varies fastest
                column_names = [f"{a}:{b}" if a else b for b in parts for a in column_names]
            names += column_names
            assign += [index] * len(column_names)
            coding.append(tuple(codes))
        return cls(terms, levels, tuple(names), tuple(assign), tuple(coding))

    @staticmethod
    def _indicator_coded(terms: Terms, levels: dict) -> set[tuple[int, str]]:
        """(term index, factor) pairs coded by an indicator per level, as R's model.c decides
        (TermCode): a factor gets contrasts if the term without it is empty or contained in an
        earlier term; without an intercept, the first factor of the first term holding one gets
        indicators."""
        full = set()
        for index, term in enumerate(terms.terms):
            for variable in term.variables:
                margin = set(term.variables) - {variable}
                earlier = any(margin <= set(t.variables) for t in terms.terms[:index])
                if variable in levels and margin and not earlier:
                    full.add((index, variable))
        if not terms.intercept:
            first = next(
                ((i, v) for i, t in enumerate(terms.terms) for v in t.variables if v in levels),
                None,
            )
            if first is not None:
                full.add(first)
        return full

    def matrix(self, frame: pd.DataFrame) -> np.ndarray:
        """The model matrix of ``frame`` (any rows with the columns), in this design's coding."""
        n = len(frame)
        columns = [np.ones((n, 1))] if self.terms.intercept else []
        for term, codes in zip(self.terms.terms, self.coding, strict=True):
            block = np.ones((n, 1))
            for variable, code in zip(term.variables, codes, strict=True):
                values = frame[column_of(variable)].to_numpy()
                if code is None:
                    part = values.astype(float)[:, None]
                else:
                    part = np.column_stack([values == level for level in code]).astype(float)
                # first variable fastest: column (i, j) of block x part at j * width + i
                block = (part[:, :, None] * block[:, None, :]).reshape(n, -1)
            columns.append(block)
        return np.hstack(columns) if columns else np.ones((n, 0))


def check_complete(frame: pd.DataFrame, columns: tuple[str, ...], source: str = "rounds") -> None:
    """A model reads these columns; a blank in one would silently drop rows in R (na.omit)."""
    for column in columns:
        if column not in frame.columns:
            raise DataError(f"the model uses the column {column}, which the {source} lack")
        blank = int(frame[column].isna().sum())
        if blank:
            raise DataError(
                f"the model uses {column}, which is blank in {blank} of the {len(frame)} {source}"
                " (for example rounds against an agent have no partner_id)"
            )
