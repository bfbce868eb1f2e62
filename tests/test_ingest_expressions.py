"""Region algebra: results against a brute-force set oracle; errors name the problem."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from tasks.ingest.expressions import evaluate, names, parse, variant_masks
from tasks.vocab import PathVariant

RNG = np.random.default_rng(7)
MASKS = {n: RNG.random((9, 11)) < 0.4 for n in ("R1", "R2", "R3", "R4", "R5", "R6")}
SETS = {n: {tuple(ix) for ix in np.argwhere(m)} for n, m in MASKS.items()}


def as_set(mask):
    return {tuple(ix) for ix in np.argwhere(mask)}


@pytest.mark.parametrize("expr, oracle", [
    ("R1 | R4 | R5", SETS["R1"] | SETS["R4"] | SETS["R5"]),
    ("R6|R3", SETS["R6"] | SETS["R3"]),
    ("R1 & R2", SETS["R1"] & SETS["R2"]),
    ("R1 | R4 - R5", (SETS["R1"] | SETS["R4"]) - SETS["R5"]),       # left to right
    ("R1 | (R4 - R5)", SETS["R1"] | (SETS["R4"] - SETS["R5"])),
    ("R1 - (R2 | R3) & R4", (SETS["R1"] - (SETS["R2"] | SETS["R3"])) & SETS["R4"]),
    ("((R6))", SETS["R6"]),
])
def test_evaluate_matches_set_oracle(expr, oracle):
    assert as_set(evaluate(expr, MASKS)) == oracle


NAMES = st.sampled_from(sorted(MASKS))
TREES = st.recursive(NAMES, lambda sub: st.tuples(sub, st.sampled_from("|&-"), sub), max_leaves=8)


def render(t):
    return t if isinstance(t, str) else f"({render(t[0])} {t[1]} {render(t[2])})"


def oracle(t):
    if isinstance(t, str):
        return SETS[t]
    a, b = oracle(t[0]), oracle(t[2])
    return {"|": a | b, "&": a & b, "-": a - b}[t[1]]


@settings(max_examples=60, deadline=None)
@given(TREES)
def test_random_expressions_match_oracle(tree):
    assert as_set(evaluate(render(tree), MASKS)) == oracle(tree)


def test_result_is_a_fresh_bool_array():
    out = evaluate("R1", MASKS)
    assert out.dtype == bool and out is not MASKS["R1"]
    out[:] = False
    assert MASKS["R1"].any()


def test_names_in_order_without_repeats():
    assert names("R1 | R4 - (R1 & R5)") == ["R1", "R4", "R5"]


def test_variant_masks_spec_unions():
    west = PathVariant("west", "R1 | R4 | R5", "R6 | R3", "R1")
    ts, tc, av = variant_masks(west, MASKS)
    assert as_set(ts) == SETS["R1"] | SETS["R4"] | SETS["R5"]
    assert as_set(tc) == SETS["R6"] | SETS["R3"]
    assert as_set(av) == SETS["R1"]


def test_unknown_layer_is_named_with_position():
    with pytest.raises(ValueError, match=r"unknown layer 'R9' at position 5"):
        evaluate("R1 | R9", MASKS)


@pytest.mark.parametrize("expr, msg", [
    ("R1 + R2", r"bad token '\+' at position 3"),
    ("R1 |", r"at end of input"),
    ("(R1 | R2", r"missing '\)'"),
    ("R1 R2", r"unexpected 'R2' at position 3"),
    ("R1 | )", r"got '\)' at position 5"),
    ("", r"empty"),
    ("__import__('os')", r"bad token"),
])
def test_syntax_errors(expr, msg):
    with pytest.raises(ValueError, match=msg):
        parse(expr)


def test_mismatched_shapes_rejected():
    with pytest.raises(ValueError, match="different shapes"):
        evaluate("A | B", {"A": np.zeros((2, 2), bool), "B": np.zeros((3, 2), bool)})
