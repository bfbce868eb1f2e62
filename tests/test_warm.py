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


@pytest.mark.parametrize("family, method", [("solve-serial", "levelset"), ("solve-parallel", "levelset"),
                                            ("solve-sweep", "sweep")])
def test_a_solver_family_compiles_its_own_solver(family, method, monkeypatch):
    """Each solver family runs its own method (solve-sweep once ran the level set: its name also
    starts with "solve-"), so the stationary solver's kernels are compiled before the suite."""
    import tasks.solve

    called = []
    real = tasks.solve.mttr     # the function (tasks/solve/__init__.py), which compile_family imports

    def recording(*a, **kw):
        called.append(kw.get("method", "levelset"))
        return real(*a, **kw)

    monkeypatch.setattr("tasks.solve.mttr", recording)
    warm.compile_family(family)
    assert called == [method]
