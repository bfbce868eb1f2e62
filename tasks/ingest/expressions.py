"""Region algebra over named mask layers: ``"R1 | R4 - R5"``, ``"(R6 | R3) & water"``.

Operators (one precedence level, left to right, like set algebra in most GIS tools):
``|`` union, ``&`` intersection, ``-`` difference; parentheses group. Names are layer names
(letters, digits, ``_``, ``.``, starting with a letter or ``_``). A hand-written
recursive-descent parser rather than ``eval``: configuration files are untrusted input and the
grammar is five tokens. Masks are boolean arrays of one shape (``[iy, ix]``, y up).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

_TOKEN = re.compile(r"\s*(?:(?P<name>[A-Za-z_][A-Za-z0-9_.]*)|(?P<op>[|&\-()]))")


@dataclass(frozen=True)
class Name:
    name: str
    pos: int


@dataclass(frozen=True)
class BinOp:
    op: str  # "|", "&", "-"
    left: "Name | BinOp"
    right: "Name | BinOp"


def _tokenize(expr: str) -> list[tuple[str, str, int]]:
    tokens, pos = [], 0
    while pos < len(expr):
        if expr[pos:].strip() == "":
            break
        m = _TOKEN.match(expr, pos)
        if m is None:
            bad = expr[pos:].lstrip()[0]
            where = pos + (len(expr[pos:]) - len(expr[pos:].lstrip()))
            raise ValueError(f"region expression {expr!r}: bad token {bad!r} at position {where}")
        kind = "name" if m.group("name") else "op"
        tokens.append((kind, m.group(kind), m.start(kind)))
        pos = m.end()
    return tokens


def parse(expr: str) -> "Name | BinOp":
    """Parse ``expr`` into a tree; ValueError naming the bad token and its position."""
    if not isinstance(expr, str):
        raise ValueError(f"region expression must be a string, got {type(expr).__name__}")
    tokens = _tokenize(expr)
    if not tokens:
        raise ValueError(f"region expression {expr!r} is empty")
    i = 0

    def peek():
        return tokens[i] if i < len(tokens) else None

    def operand():
        nonlocal i
        tok = peek()
        if tok is None:
            raise ValueError(f"region expression {expr!r}: expected a layer name or '(' at end of input")
        kind, text, pos = tok
        if kind == "name":
            i += 1
            return Name(text, pos)
        if text == "(":
            i += 1
            node = expression()
            close = peek()
            if close is None or close[1] != ")":
                where = close[2] if close else len(expr)
                raise ValueError(f"region expression {expr!r}: missing ')' for '(' at position {pos} (at position {where})")
            i += 1
            return node
        raise ValueError(f"region expression {expr!r}: expected a layer name or '(' but got {text!r} at position {pos}")

    def expression():
        nonlocal i
        node = operand()
        while (tok := peek()) is not None and tok[1] in "|&-" and tok[0] == "op":
            i += 1
            node = BinOp(tok[1], node, operand())
        return node

    tree = expression()
    if i != len(tokens):
        kind, text, pos = tokens[i]
        raise ValueError(f"region expression {expr!r}: unexpected {text!r} at position {pos}")
    return tree


def names(expr: str) -> list[str]:
    """Layer names used in ``expr`` (in order of appearance, without repeats)."""
    out: list[str] = []

    def walk(node):
        if isinstance(node, Name):
            if node.name not in out:
                out.append(node.name)
        else:
            walk(node.left)
            walk(node.right)

    walk(parse(expr))
    return out


def evaluate(expr: str, masks: dict[str, np.ndarray]) -> np.ndarray:
    """Boolean mask of ``expr`` over ``masks`` (name -> bool array, all one shape)."""
    tree = parse(expr)
    shapes = {np.shape(m) for m in masks.values()}
    if len(shapes) > 1:
        raise ValueError(f"region masks have different shapes: {sorted(shapes)}")

    def ev(node):
        if isinstance(node, Name):
            if node.name not in masks:
                raise ValueError(
                    f"region expression {expr!r}: unknown layer {node.name!r} at position {node.pos} "
                    f"(known: {', '.join(sorted(masks))})")
            return np.asarray(masks[node.name], dtype=bool)
        a, b = ev(node.left), ev(node.right)
        if node.op == "|":
            return a | b
        if node.op == "&":
            return a & b
        return a & ~b

    return np.array(ev(tree), dtype=bool, copy=True)


def variant_masks(variant, masks: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_shore, t_center, avoid) boolean masks of a :class:`tasks.vocab.PathVariant`."""
    return (evaluate(variant.t_shore, masks), evaluate(variant.t_center, masks),
            evaluate(variant.avoid, masks))
