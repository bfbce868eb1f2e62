"""tasks.warm (run by ``make test`` before the suite): each family's warm-up solves or locates
for real and checks its answer; an unknown family is named."""

import pytest

from tasks import warm


@pytest.mark.parametrize("family", warm.FAMILIES)
def test_each_family_compiles_and_checks_its_answer(family):
    warm.compile_family(family)


def test_an_unknown_family_is_named():
    with pytest.raises(ValueError, match="unknown family 'gpu'.*solve-serial"):
        warm.compile_family("gpu")


def test_main_with_a_family_runs_it_in_this_process():
    assert warm.main(["solve-serial"]) == 0
