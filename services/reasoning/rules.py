"""The rule files under ontology/rules/ as one clingo program: load, check, solve.

The program is stratified (no choice rules, no even loops through ``not``), so each
iteration has exactly one answer set; ``solve`` checks that instead of assuming it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import clingo
from clingo import ast


class RuleFileError(ValueError):
    """A rule file does not parse or ground; the message names the file and line."""


@dataclass(frozen=True, slots=True)
class RuleInfo:
    """Where a rule comes from, for explanations."""

    index: int
    file: str
    line: int
    text: str  # the rule as clingo prints it
    comment: str  # the comment block right above it in the file


def default_rules_dir() -> Path:
    return Path(__file__).resolve().parents[2] / "ontology" / "rules"


class RuleProgram:
    """All ``*.lp`` files of a folder, in name order, checked at construction."""

    def __init__(self, rules_dir: str | Path | None = None) -> None:
        self.rules_dir = Path(rules_dir) if rules_dir is not None else default_rules_dir()
        self.files = sorted(self.rules_dir.glob("*.lp"))
        if not self.files:
            raise RuleFileError(f"no rule files (*.lp) in {self.rules_dir}")
        self.text = "\n".join(f.read_text() for f in self.files)
        self.statements = self._parse()  # parsed once; each solve adds them without parsing
        self.rules = [s for s in self.statements if s.ast_type == ast.ASTType.Rule]
        self.solve("")  # grounding errors (unsafe variables, ...) surface here, at start

    def _parse(self) -> list[ast.AST]:
        statements: list[ast.AST] = []
        messages: list[str] = []

        try:
            ast.parse_files([str(f) for f in self.files], statements.append,
                            logger=lambda _code, msg: messages.append(msg), message_limit=20)
        except RuntimeError as exc:
            detail = "; ".join(m.strip() for m in messages) or str(exc)
            raise RuleFileError(f"malformed rule file: {detail}") from None
        return statements

    def solve(self, facts: str, shown_only: bool = True) -> list[clingo.Symbol]:
        """Ground the program with ``facts`` and return the atoms of its single answer set."""
        messages: list[str] = []
        ctl = clingo.Control(["--warn=none"], logger=lambda _c, m: messages.append(m),
                             message_limit=20)
        try:
            with ast.ProgramBuilder(ctl) as builder:
                for statement in self.statements:
                    builder.add(statement)
            ctl.add("base", [], facts)
            ctl.ground([("base", [])])
        except RuntimeError as exc:
            detail = "; ".join(m.strip() for m in messages) or str(exc)
            raise RuleFileError(f"rules failed to ground: {detail}") from None
        models: list[list[clingo.Symbol]] = []
        ctl.solve(on_model=lambda m: models.append(
            m.symbols(shown=True) if shown_only else m.symbols(atoms=True)))
        if len(models) != 1:
            raise RuntimeError(f"rule program has {len(models)} answer sets, expected exactly 1")
        return models[0]

    def rule_infos(self) -> list[RuleInfo]:
        lines = {f: f.read_text().splitlines() for f in self.files}
        infos = []
        for i, rule in enumerate(self.rules):
            loc = rule.location.begin
            path = Path(loc.filename)
            comment = _comment_above(lines.get(path, []), loc.line)
            infos.append(RuleInfo(i, path.name, loc.line, str(rule), comment))
        return infos


def _comment_above(lines: list[str], line: int) -> str:
    """The contiguous ``%`` comment block ending just above (1-based) ``line``."""
    block: list[str] = []
    i = line - 2
    # Skip the rule lines that belong to the previous rule in the same paragraph.
    while i >= 0 and lines[i].strip() and not lines[i].lstrip().startswith("%"):
        i -= 1
    while i >= 0 and lines[i].lstrip().startswith("%"):
        block.append(lines[i].lstrip()[1:].strip())
        i -= 1
    return " ".join(reversed(block))
