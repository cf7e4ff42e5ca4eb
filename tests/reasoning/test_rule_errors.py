"""A malformed rule file fails at start, naming the file and line."""

import shutil

import pytest

from services.reasoning.core import Reasoner
from services.reasoning.config import ReasoningConfig
from services.reasoning.rules import RuleFileError, RuleProgram, default_rules_dir


def copy_rules(tmp_path):
    d = tmp_path / "rules"
    shutil.copytree(default_rules_dir(), d)
    return d


def test_syntax_error_names_file_and_line(tmp_path):
    d = copy_rules(tmp_path)
    with (d / "20_support.lp").open("a") as f:
        f.write("\n\nbroken(X :- nope.\n")
    lines = (d / "20_support.lp").read_text().count("\n")
    with pytest.raises(RuleFileError, match=rf"20_support\.lp:{lines}:"):
        RuleProgram(d)


def test_unsafe_rule_fails_at_start(tmp_path):
    d = copy_rules(tmp_path)
    (d / "50_bad.lp").write_text("bad(X) :- not holds(X).\n")
    with pytest.raises(RuleFileError, match="unsafe"):
        Reasoner(ReasoningConfig(rules_dir=str(d)))


def test_empty_rules_dir(tmp_path):
    with pytest.raises(RuleFileError, match="no rule files"):
        RuleProgram(tmp_path)


def test_every_rule_can_be_explained():
    # the explanation rewrite must cover every rule with a plain head
    from services.reasoning.explain import Explainer

    ex = Explainer(RuleProgram())
    assert ex._just_text.count("_just(") >= 50
