"""The provider contract: every term of every provider agrees at seeded random states.

Three providers fill the same records (:mod:`biped_slide.terms`):
Pinocchio/NumPy (the model's terms from Pinocchio's algorithms, the
equations' from their NumPy twins written from Pinocchio's quantities), the
generated functions in-process (CasADi) and the same functions compiled to C.
Each pair is compared field by field, with the shape each field must have.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from biped_slide.model import BipedModel
from biped_slide.providers import PinocchioProvider, casadi_provider, compiled_provider
from biped_slide.terms import (
    EQUATION_TERM_NAMES,
    MODEL_TERM_NAMES,
    EquationTerms,
    ModelTerms,
    term_docs,
    term_shape,
)
from tests.conftest import random_states

#: Pinocchio's recursive algorithms and the Lagrangian mirror agree to this (relative to max(1, |value|)).
TOL_MODEL = 1e-10
#: The generated function compiled and in-process: the same arithmetic.
TOL_SAME_CODE = 1e-12


@pytest.fixture(scope="module")
def providers(model: BipedModel, sliding, standing) -> dict[str, object]:
    equations = [sliding, standing]
    return {
        "pinocchio": PinocchioProvider(model, equations),
        "casadi": casadi_provider(model, equations),
        "compiled": compiled_provider(model, equations),
    }


def _values(record: ModelTerms | EquationTerms) -> dict[str, np.ndarray | float]:
    return {f.name: getattr(record, f.name) for f in fields(record)}


def _check_shapes(record, cls: type, model: BipedModel, where: str) -> None:
    assert isinstance(record, cls), where
    for name, value in _values(record).items():
        shape = term_shape(cls, name, model.nq, model.n_posture)
        if shape == ():
            assert isinstance(value, float), f"{where}: {name} must be a float, is {type(value).__name__}"
        else:
            assert isinstance(value, np.ndarray) and value.shape == shape, f"{where}: {name} has {np.shape(value)}"


def _compare(a, b, tol: float, where: str) -> None:
    for name, x in _values(a).items():
        y = getattr(b, name)
        err = np.max(np.abs(np.asarray(x) - np.asarray(y))) / max(1.0, float(np.max(np.abs(y))))
        assert err <= tol, f"{where}: {name} differs by {err:.2e}"


def test_the_records_name_every_output(sliding) -> None:
    assert MODEL_TERM_NAMES == tuple(f.name for f in fields(ModelTerms))
    assert EQUATION_TERM_NAMES == tuple(sliding.term_outputs())
    assert set(term_docs(ModelTerms)) == set(MODEL_TERM_NAMES)
    docs = term_docs(ModelTerms).values()
    assert all("Eq." in doc or "[" in doc or "drift" in doc or "Jacobian" in doc for doc in docs)


def test_every_model_term_of_every_provider(model: BipedModel, providers) -> None:
    for k, (q, v) in enumerate(random_states(41, 40)):
        records = {kind: p.model_terms(q, v) for kind, p in providers.items()}
        for kind, rec in records.items():
            _check_shapes(rec, ModelTerms, model, f"{kind} state {k}")
        # the compiled record is refilled in place: take a copy before the next call
        compiled = ModelTerms(**{n: np.array(x) if isinstance(x, np.ndarray) else x
                                 for n, x in _values(records["compiled"]).items()})  # fmt: skip
        _compare(records["casadi"], records["pinocchio"], TOL_MODEL, f"casadi vs pinocchio, state {k}")
        _compare(compiled, records["pinocchio"], TOL_MODEL, f"compiled vs pinocchio, state {k}")
        _compare(compiled, records["casadi"], TOL_SAME_CODE, f"compiled vs casadi, state {k}")


@pytest.mark.parametrize("equation", ["sliding", "standing"])
def test_every_equation_term_of_every_provider(model: BipedModel, providers, equation: str) -> None:
    rng = np.random.default_rng(42)
    evaluators = {kind: p.equation(equation) for kind, p in providers.items()}
    for k, (q, v) in enumerate(random_states(43, 40)):
        params = {name: float(rng.uniform(-0.3, 0.5)) for name in evaluators["casadi"].parameters}
        records = {kind: ev(q[2:], v[2:], params) for kind, ev in evaluators.items()}
        for kind, rec in records.items():
            _check_shapes(rec, EquationTerms, model, f"{kind} {equation} state {k}")
        _compare(records["casadi"], records["pinocchio"], TOL_MODEL, f"{equation}: casadi vs NumPy twin, state {k}")
        _compare(records["compiled"], records["pinocchio"], TOL_MODEL, f"{equation}: compiled vs twin, state {k}")
        _compare(records["compiled"], records["casadi"], TOL_SAME_CODE, f"{equation}: compiled vs casadi, state {k}")


def test_the_compiled_record_is_reused_and_refreshed(model: BipedModel, providers) -> None:
    p = providers["compiled"]
    (q1, v1), (q2, v2) = random_states(44, 2)
    a = p.model_terms(q1, v1)
    lc1, d1 = a.Lc, a.D.copy()
    b = p.model_terms(q2, v2)
    assert a is b  # no allocation per call
    assert b.Lc != lc1 and not np.array_equal(b.D, d1)
    np.testing.assert_allclose(b.D, model.mass_matrix(q2), atol=TOL_MODEL)


def test_bad_parameters_and_names_are_refused(providers) -> None:
    from biped_slide.errors import BipedSlideError

    for kind, p in providers.items():
        with pytest.raises(BipedSlideError, match=r"equation 'sliding' takes the parameters \['mu'\], got \[\]"):
            p.equation("sliding")(np.zeros(3), np.zeros(3), {})
        with pytest.raises(BipedSlideError, match="takes the parameters"):
            p.equation("sliding")(np.zeros(3), np.zeros(3), {"mu": 0.1, "nu": 0.2})
        with pytest.raises(BipedSlideError, match="walking"):
            p.equation("walking")
        assert set(p.equations) == {"sliding", "standing"}, kind
