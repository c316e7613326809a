"""The answer normaliser (``annotators.answers``): one rule for every comparison of answers."""
import pytest

from annotators.answers import compact, normalise, same_answer, tokens
from annotators.judges import offline_score

SAME = [("pier 3", "pier3"), ("Pier 3", "PIER-3"), ("pier #3", "pier three"), ("three", "3"), ("Three.", " 3 "),
        ("twenty-one", "21"), ("The red car.", "red car"), ("fire station", "firestation"), ("grey", "Gray"),
        ("12 metres", "12m"), ("1,000", "1000"), ("3rd", "3"), ("none", "0"), ("Bay  7", "bay\t7")]
DIFFERENT = [("pier 3", "pier 4"), ("pier 3", "pier 13"), ("red", "blue"), ("3", "13"), ("yes", "no"),
             ("open", "closed"), ("K7X 3PL", "K7X 3P")]


@pytest.mark.parametrize("a, b", SAME)
def test_the_same_answer_however_written(a, b):
    assert same_answer(a, b) and same_answer(b, a)
    assert offline_score(a, b) == 5 and offline_score(b, a) == 5


@pytest.mark.parametrize("a, b", DIFFERENT)
def test_different_answers_stay_different(a, b):
    assert not same_answer(a, b)
    assert offline_score(a, b) < 5


def test_tokens_and_the_comparison_key():
    assert tokens("The Pier #3!") == ["pier", "3"] and normalise("The Pier #3!") == "pier 3"
    assert compact(tokens("pier 3")) == compact(tokens("pier3")) == "pier3"
    assert tokens("1.5 m") == ["1.5", "m"] and tokens("AB-12") == ["ab", "12"]
    # the question's own words are dropped from a number answer before comparing
    assert offline_score("3", "three crates", "How many crates are on the pallet?") == 5


def test_the_oracle_verifies_an_answer_written_without_its_space(monkeypatch):
    """Stage 5's self-consistency check (the oracle) compares through ``same_answer``."""
    from types import SimpleNamespace

    import annotators.oracle as oracle
    monkeypatch.setattr(oracle, "_legible", lambda view, name: True)
    part = SimpleNamespace(name="sign", answer="pier 3")
    assert oracle.OracleQAVerifier._one(None, SimpleNamespace(answer="Pier3"), part).ok
    assert not oracle.OracleQAVerifier._one(None, SimpleNamespace(answer="pier 4"), part).ok


def test_rejudge_lists_the_verdicts_a_normaliser_change_moves():
    from bench.rejudge import moved
    flight = {"episode": "e", "seed": 0, "question": "What is the building?", "scored": True, "score": 1.0}
    metrics = {"policies": {"p": {"episodes": [
        dict(flight, reference="fire station", answer="firestation", correct=False),   # spaces only: now correct
        dict(flight, reference="fire station", answer="fire station", correct=True),   # unchanged
        dict(flight, reference="fire station", answer="bakery", correct=False)]}}}
    n, changed = moved(metrics)["p"]
    assert n == 3 and [(c[2], c[3]) for c in changed] == [("fire station", "firestation")]
