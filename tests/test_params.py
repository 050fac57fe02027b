"""Method parameters: one typed definition in the engine gives the docs, the parser and the values."""

from __future__ import annotations

import pytest

import loopsieve as ls
from loopsieve.bench.experiment import ExperimentError, parse_method
from loopsieve.optimize import parse_param, resolve_params


def test_docs_carry_kind_choices_and_range():
    docs = {m["name"]: {p["name"]: p for p in m["params"]} for m in ls.methods()}
    assert docs["dcs"]["phi"]["kind"] == "float" and docs["dcs"]["phi"]["range"] == "a finite value > 0"
    assert docs["sc"]["switch"]["kind"] == "choice" and docs["sc"]["switch"]["choices"] == [
        "linear",
        "sigmoid",
    ]
    assert docs["cps"]["window"]["kind"] == "count" and docs["cps"]["window"]["range"] == "in [1, ∞)"
    assert docs["gnc"]["weight_tolerance"]["range"] == "in [0, 0.5)"
    assert docs["cps"]["final_optimization"]["kind"] == "bool"
    assert "range" not in docs["l2"]["max_iterations"]
    for name, params in docs.items():  # every method resolves its defaults, in documented order
        assert list(resolve_params(name, {})) == list(params)


def test_text_is_parsed_by_the_engine():
    assert parse_param("dcs", "phi=5") == ("phi", 5.0)
    assert parse_param("sc", "switch=Sigmoid") == ("switch", "sigmoid")
    assert parse_param("cps", "cluster_factors=off") == ("cluster_factors", False)
    assert parse_param("gnc", "max_outer_iterations=7") == ("max_outer_iterations", 7)
    assert resolve_params("dcs", {"phi": 2})["phi"] == 2.0
    assert resolve_params("dcs", {})["relative_cost_tolerance"] == 1e-10


@pytest.mark.parametrize(
    ("method", "text", "message"),
    [
        ("dcs", "phi=-1", "must be a finite value > 0"),
        ("dcs", "phi=nan", "must be a finite value > 0"),
        ("cps", "window=0", r"must be in \[1, ∞\)"),
        ("gnc", "confidence=1", r"must be in \(0, 1\)"),
        ("maxmix", "null_weight=0", r"must be in \(0, 1\]"),
        ("sc", "max_iterations=-1", "integer"),
        ("sc", "switch=cubic", "linear | sigmoid"),
        ("cps", "dense_clusters=maybe", "true or false"),
        ("dcs", "sigma=1", "has no parameter"),
        ("dcs", "phi", "name=value"),
    ],
)
def test_bad_values_are_refused_before_any_work(method, text, message):
    with pytest.raises(ls.ParameterError, match=message):
        parse_param(method, text)


def test_a_sweep_refuses_a_bad_method_parameter_when_it_is_parsed():
    with pytest.raises((ls.ParameterError, ExperimentError), match="must be a finite value > 0"):
        parse_method("dcs(phi=-1)")


def test_type_stubs_cover_the_engine():
    import ast
    import pathlib

    from loopsieve import _core

    stub = ast.parse((pathlib.Path(_core.__file__).parent / "_core.pyi").read_text())
    top = {n.name for n in stub.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
    # module constants, declared with their type (`UPDATE_ITERATIONS: int`)
    constants = {
        n.target.id: n.annotation.id
        for n in stub.body
        if isinstance(n, ast.AnnAssign)
        and isinstance(n.target, ast.Name)
        and isinstance(n.annotation, ast.Name)
    }
    assert all(type(getattr(_core, k)).__name__ == t for k, t in constants.items()), constants
    top |= set(constants)
    graph = next(n for n in stub.body if isinstance(n, ast.ClassDef) and n.name == "Graph")
    methods = {n.name for n in graph.body if isinstance(n, ast.FunctionDef)}
    assert {n for n in dir(_core) if not n.startswith("_")} <= top
    assert {n for n in dir(_core.Graph) if not n.startswith("_")} == methods
    report = next(n for n in stub.body if isinstance(n, ast.ClassDef) and n.name == "Report")
    fields = {n.target.id for n in report.body if isinstance(n, ast.AnnAssign)}
    assert {n for n in dir(_core.Report) if not n.startswith("_")} == fields
    assert (pathlib.Path(_core.__file__).parent / "py.typed").exists()
