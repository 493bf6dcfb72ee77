"""lme4's model formulas, read as R reads them: ``success ~ opponent * condition + block_order +
(1 + opponent | participant_id)``.

The fixed part follows R's ``terms()``: ``+`` and ``-`` add and remove terms, ``a * b`` is
``a + b + a:b``, ``(a + b)^2`` every interaction up to order 2, ``a / b`` is ``a + a:b``, ``0`` or
``-1`` drops the intercept, and the terms are ordered by degree (main effects first), keeping their
order of appearance within a degree. A variable is a column, or ``factor(column)`` to read a
numeric column as a factor. Random-effect terms are ``(expr | group)`` and lme4's uncorrelated
``(expr || group)``, which lme4 expands into one term per term of ``expr``: ``(1 + x || g)`` is
``(1 | g) + (0 + x | g)`` (for a factor ``x`` the second is still one correlated block, as in lme4).

Pure Python, no NumPy: the protocol's schema checks a study's formula with it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from itertools import combinations

#: The paper's model (SPEC §5), the default of `corridor analyze` and of the protocol.
DEFAULT_FORMULA = "success ~ opponent * condition + block_order + (1 | participant_id)"
RESPONSE = "success"
#: Round-export columns a formula may use, and whether each is a factor or a number.
FACTORS = ("opponent", "condition", "own_objective", "participant_id", "partner_id", "partner_kind")
NUMBERS = ("block_order", "round_index")
_TOKEN = re.compile(r"\s*(?:(\|\||[-+*/:^~()|])|(\d+)|([A-Za-z.][A-Za-z0-9_.]*))")


class FormulaError(ValueError):
    """A formula that cannot be read or fitted, with a message naming the problem."""


@dataclass(frozen=True)
class Term:
    """A product of variables (a main effect has one), in the formula's variable order."""

    variables: tuple[str, ...]

    @property
    def label(self) -> str:
        return ":".join(self.variables)


@dataclass(frozen=True)
class Terms:
    """The terms of one side of a bar, or of the fixed part: R's ``terms()`` of it."""

    terms: tuple[Term, ...]
    intercept: bool

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(t.label for t in self.terms)

    def without(self, labels) -> Terms:
        labels = set(labels)
        return Terms(tuple(t for t in self.terms if t.label not in labels), self.intercept)

    def text(self) -> str:
        """The terms as a formula's right-hand side, ``a * b`` where a term set allows it."""
        shown = list(self.labels)
        for term in self.terms:
            if len(term.variables) == 2 and set(term.variables) <= set(shown):
                first, second = term.variables
                shown[shown.index(first)] = f"{first} * {second}"
                shown = [s for s in shown if s not in (second, term.label)]
        if not self.intercept:
            return " + ".join(["0", *shown])
        return " + ".join(shown) if shown else "1"


@dataclass(frozen=True)
class RandomTerm:
    """``(terms | group)``; ``correlated`` False for a term that came from ``||``."""

    terms: Terms
    group: str
    correlated: bool = True

    def text(self) -> str:
        lead = ["1"] if self.terms.intercept else ["0"]
        inside = " + ".join(lead + list(self.terms.labels)) if self.terms.terms else lead[0]
        return f"({inside} | {self.group})"


@dataclass(frozen=True)
class Formula:
    fixed: Terms
    random: tuple[RandomTerm, ...]
    response: str = RESPONSE
    #: How the user wrote it (the ``||`` terms unexpanded), for summaries.
    source: str | None = None

    @property
    def variables(self) -> tuple[str, ...]:
        """Every variable of the fixed part, in order of first appearance."""
        return tuple(dict.fromkeys(v for t in self.fixed.terms for v in t.variables))

    @property
    def columns(self) -> tuple[str, ...]:
        """The data columns the model reads (response, fixed, random, grouping)."""
        names = [self.response, *self.variables]
        for term in self.random:
            names += [v for t in term.terms.terms for v in t.variables] + [term.group]
        return tuple(dict.fromkeys(column_of(v) for v in names))

    def with_fixed(self, fixed: Terms) -> Formula:
        return Formula(fixed, self.random, self.response)

    def text(self) -> str:
        if self.source:
            return self.source
        parts = [self.fixed.text(), *(r.text() for r in self.random)]
        return f"{self.response} ~ " + " + ".join(parts)


def column_of(variable: str) -> str:
    """The column a variable reads: ``factor(block_order)`` reads ``block_order``."""
    return variable[len("factor(") : -1] if variable.startswith("factor(") else variable


def is_factor(variable: str) -> bool:
    return variable.startswith("factor(") or variable in FACTORS


# --- parsing ------------------------------------------------------------------------------------


def _tokens(text: str) -> list[str]:
    tokens, position = [], 0
    text = text.rstrip()
    while position < len(text):
        match = _TOKEN.match(text, position)
        if not match:
            raise FormulaError(f"cannot read {text[position:].strip()!r} in the formula {text!r}")
        tokens.append(match.group(match.lastindex))
        position = match.end()
    return tokens


class _Parser:
    """Recursive descent with R's precedence: ``|`` below ``+ -``, below ``* /``, below ``:``,
    below ``^``; unary minus only as ``- term`` in a sum."""

    def __init__(self, text: str):
        self.text = text
        self.tokens = _tokens(text)
        self.position = 0

    def peek(self) -> str | None:
        return self.tokens[self.position] if self.position < len(self.tokens) else None

    def take(self, expected: str | None = None) -> str:
        token = self.peek()
        if token is None or (expected is not None and token != expected):
            wanted = f"{expected!r}" if expected else "more"
            found = "the end" if token is None else repr(token)
            raise FormulaError(f"expected {wanted}, found {found} in the formula {self.text!r}")
        self.position += 1
        return token

    def sum(self):
        if self.peek() == "-":  # a leading "- x": x removed from the implied terms
            self.take()
            node = ("-", ("1",), self.product())
        else:
            node = self.product()
        while self.peek() in ("+", "-"):
            node = (self.take(), node, self.product())
        return node

    def bars(self):
        node = self.sum()
        if self.peek() in ("|", "||"):
            bar = self.take()
            group = self.sum()
            if group[0] != "var":
                raise FormulaError(
                    f"a random-effect term's group must be one column, in {self.text!r}"
                )
            node = (bar, node, group)
        return node

    def product(self):
        node = self.interaction()
        while self.peek() in ("*", "/"):
            node = (self.take(), node, self.interaction())
        return node

    def interaction(self):
        node = self.power()
        while self.peek() == ":":
            node = (self.take(), node, self.power())
        return node

    def power(self):
        node = self.atom()
        if self.peek() == "^":
            self.take()
            exponent = self.take()
            if not exponent.isdigit() or int(exponent) < 1:
                raise FormulaError(f"^ needs a positive whole number, in {self.text!r}")
            node = ("^", node, int(exponent))
        return node

    def atom(self):
        token = self.take()
        if token == "(":
            node = self.bars()
            self.take(")")
            return ("(", node) if node[0] in ("|", "||") else node
        if token in "+-*/:^~)|" or token == "||":
            raise FormulaError(f"unexpected {token!r} in the formula {self.text!r}")
        if token.isdigit():
            if token not in ("0", "1"):
                raise FormulaError(f"only 0 and 1 can stand alone, not {token}, in {self.text!r}")
            return (token,)
        if self.peek() == "(":
            if token != "factor":
                raise FormulaError(
                    f"{token}() is not supported in a formula (only factor(column)), in "
                    f"{self.text!r}"
                )
            self.take("(")
            inner = self.take()
            self.take(")")
            return ("var", f"factor({inner})")
        return ("var", token)


def _expand(node, text: str) -> tuple[list[frozenset], bool | None]:
    """Terms (sets of variables, in order) and the intercept (None: not said)."""
    kind = node[0]
    if kind == "var":
        return [frozenset([node[1]])], None
    if kind in ("0", "1"):
        return [], kind == "1"
    if kind == "(":
        raise FormulaError(f"a random-effect term cannot be nested in another, in {text!r}")
    if kind in ("|", "||"):
        raise FormulaError(f"a random-effect term must be in parentheses, in {text!r}")
    if kind == "^":
        terms, intercept = _expand(node[1], text)
        result = list(terms)
        for order in range(2, node[2] + 1):
            result += [frozenset().union(*c) for c in combinations(terms, order)]
        return _unique(result), intercept
    left, left_intercept = _expand(node[1], text)
    right, right_intercept = _expand(node[2], text)
    if kind == "+":
        intercept = right_intercept if right_intercept is not None else left_intercept
        return _unique(left + right), intercept
    if kind == "-":
        if right_intercept is not None:  # "- 1" drops the intercept, "- 0" keeps it
            left_intercept = not right_intercept
        return [t for t in left if t not in right], left_intercept
    # (a + b):(c + d) is a:c, a:d, b:c, b:d, as R's terms() orders it.
    crossed = [a | b for a in left for b in right]
    if kind == ":":
        return _unique(crossed), None
    if kind == "*":
        return _unique(left + right + crossed), None
    if kind == "/":
        whole = frozenset().union(*left) if left else frozenset()
        return _unique(left + [whole | b for b in right]), None
    raise AssertionError(kind)  # pragma: no cover - the parser makes no other node


def _unique(terms: list[frozenset]) -> list[frozenset]:
    return list(dict.fromkeys(t for t in terms if t))


def _terms(node, text: str) -> Terms:
    """R's terms(): sorted by degree (stable), each term's variables in the order they first
    appear in the formula."""
    terms, intercept = _expand(node, text)
    position = {v: i for i, v in enumerate(dict.fromkeys(_walk(node)))}
    ordered = sorted(terms, key=len)
    return Terms(
        tuple(Term(tuple(sorted(t, key=position.__getitem__))) for t in ordered),
        True if intercept is None else intercept,
    )


def _walk(node) -> list[str]:
    """The variables of a parse tree, left to right."""
    if node[0] == "var":
        return [node[1]]
    return [v for child in node[1:] if isinstance(child, tuple) for v in _walk(child)]


def _split_sum(node) -> list:
    """The top-level summands of the right-hand side (with their signs), bars kept whole."""
    if node[0] in ("+", "-") and len(node) == 3:
        left = _split_sum(node[1])
        right = _split_sum(node[2])
        if node[0] == "-":
            right = [("neg", r) for r in right]
        return left + right
    return [node]


def parse(text: str, columns: tuple[str, ...] | None = None) -> Formula:
    """Read an lme4 formula; check its variables against ``columns`` (default: the round export's
    columns). Raises :class:`FormulaError` naming what it cannot read or use."""
    if not isinstance(text, str) or "~" not in text:
        raise FormulaError(f"a formula needs a response and '~', as in {DEFAULT_FORMULA!r}")
    parser = _Parser(text)
    response = parser.take()
    parser.take("~")
    if response != RESPONSE:
        raise FormulaError(f"the response must be {RESPONSE}, not {response!r}")
    rhs = parser.sum()
    if parser.peek() is not None:
        raise FormulaError(f"cannot read {parser.peek()!r} in the formula {text!r}")
    fixed_parts, random = [], []
    for part in _split_sum(rhs):
        negated = part[0] == "neg"
        node = part[1] if negated else part
        if node[0] == "(":
            if negated:
                raise FormulaError(f"a random-effect term cannot be subtracted, in {text!r}")
            random.append(node[1])
        else:
            fixed_parts.append(part)
    fixed_node = ("1",)
    for part in fixed_parts:
        fixed_node = ("-", fixed_node, part[1]) if part[0] == "neg" else ("+", fixed_node, part)
    fixed = _terms(fixed_node, text)
    terms = []
    for bar, inside, group in random:
        block = _terms(inside, text)
        if bar == "|":
            terms.append(RandomTerm(block, group[1]))
            continue
        if block.intercept:
            terms.append(RandomTerm(Terms((), True), group[1], correlated=False))
        terms += [RandomTerm(Terms((t,), False), group[1], correlated=False) for t in block.terms]
    if not terms:
        raise FormulaError(
            f"the formula has no random-effect term, such as (1 | participant_id): {text!r}"
        )
    formula = Formula(fixed, tuple(terms), response, " ".join(text.split()))
    _check_variables(formula, columns)
    return formula


def _check_variables(formula: Formula, columns: tuple[str, ...] | None) -> None:
    known = set(FACTORS + NUMBERS) if columns is None else set(columns)
    groups = tuple(r.group for r in formula.random)
    for variable in (
        formula.variables
        + groups
        + tuple(v for r in formula.random for t in r.terms.terms for v in t.variables)
    ):
        column = column_of(variable)
        if column == RESPONSE:
            raise FormulaError(f"the response {RESPONSE} cannot also be a predictor")
        if column not in known:
            raise FormulaError(
                f"the formula uses {column!r}, which is not a column of the rounds "
                f"(they have: {', '.join(sorted(known - {RESPONSE}))})"
            )
    for term in formula.random:
        if term.group in NUMBERS:
            raise FormulaError(
                f"a random effect's group must be a factor column such as participant_id, not "
                f"{term.group!r}"
            )
