"""Explanations for ``hang why "<triple>"``: the rule and the facts a belief came from.

Derived from the clingo program itself: every rule ``H :- B1, ..., Bn.`` of ontology/rules/ is
rewritten (clingo.ast) into ``_just(I, H, (B1, ..., Bn)) :- H, B1, ..., Bn.`` and grounded
over the atoms of the last answer set. Each ``_just`` atom is one rule instance whose body is
true in the model, so it names the rule (file, line, comment) and the ground facts it used.
Negative body literals appear as ``naf(A)`` ("A could not be derived").
"""

from __future__ import annotations

from dataclasses import dataclass

import clingo
from clingo import ast

from services.reasoning.rules import RuleInfo, RuleProgram

SCHEMA_TERMS = ("contact", "support", "movement", "transportation")


@dataclass(frozen=True, slots=True)
class Justification:
    atom: str
    rule: RuleInfo
    body: tuple[str, ...]  # ground body literals; "not A" for default negation


@dataclass(frozen=True, slots=True)
class Explanation:
    atom: str
    holds: bool
    because: tuple[Justification, ...]  # one per rule instance deriving it
    inputs: tuple[str, ...]  # the atom is an input fact (obs, prev, entity, ...)

    def text(self) -> str:
        if not self.holds:
            return f"{self.atom}: not believed"
        lines = [f"{self.atom}"]
        if self.inputs:
            lines.append(f"  input fact: {', '.join(self.inputs)}")
        for j in self.because:
            lines.append(f"  by {j.rule.file}:{j.rule.line}  {j.rule.comment}")
            lines.append(f"     rule: {j.rule.text}")
            lines.append(f"     from: {', '.join(j.body) if j.body else '(no premises)'}")
        return "\n".join(lines)


def atom_from_text(text: str) -> clingo.Symbol:
    """``"support mug_1 hook_1"`` or ``"holds(support(mug_1,hook_1))"`` as an atom.

    Triples naming a schema (contact, support, movement, transportation) mean the reified
    situation ``holds(...)``; contact arguments are put in their canonical (sorted) order.
    """
    text = text.strip()
    if "(" in text:
        return clingo.parse_term(text)
    words = text.split()
    if not words:
        raise ValueError("empty triple")
    pred, args = words[0], words[1:]
    if pred.startswith("-"):
        raise ValueError(f"explain a belief, not a negated triple: {text!r}")
    if pred == "contact":
        args = sorted(args)
    term = clingo.parse_term(f"{pred}({','.join(args)})" if args else pred)
    return clingo.Function("holds", [term]) if pred in SCHEMA_TERMS else term


class Explainer:
    def __init__(self, program: RuleProgram) -> None:
        self.program = program
        self.infos = program.rule_infos()
        self._just_text = "\n".join(
            str(j) for i, rule in enumerate(program.rules) if (j := _justify(i, rule)) is not None)

    def explain(self, facts: str, text: str) -> Explanation:
        atom = atom_from_text(text)
        model = self.program.solve(facts, shown_only=False)
        model_set = set(model)
        if atom not in model_set:
            return Explanation(str(atom), False, (), ())
        justs = self._justifications(model)
        because = tuple(j for j in justs if j.atom == str(atom))
        inputs = tuple(line.rstrip(".") for line in facts.replace(".", ".\n").splitlines()
                       if line.strip().rstrip(".") == str(atom))
        return Explanation(str(atom), True, because, inputs)

    def explain_tree(self, facts: str, text: str, depth: int = 3) -> str:
        """The explanation and, recursively to ``depth``, those of its premises."""
        atom = str(atom_from_text(text))
        model = self.program.solve(facts, shown_only=False)
        if atom not in {str(a) for a in model}:
            return f"{atom}: not believed"
        by_head: dict[str, list[Justification]] = {}
        for j in self._justifications(model):
            by_head.setdefault(j.atom, []).append(j)
        lines: list[str] = []

        def walk(a: str, level: int, seen: frozenset[str]) -> None:
            pad = "    " * level
            justs = by_head.get(a, [])
            if not justs:
                lines.append(f"{pad}{a}  [input]")
                return
            lines.append(f"{pad}{a}")
            for j in justs[:1] if level else justs:  # first derivation below the top
                lines.append(f"{pad}  <- {j.rule.file}:{j.rule.line} {j.rule.comment[:80]}")
                for b in j.body:
                    if b.startswith("not ") or b in seen or level + 1 >= depth:
                        lines.append(f"{pad}    {b}")
                    else:
                        walk(b, level + 1, seen | {b})

        walk(atom, 0, frozenset({atom}))
        return "\n".join(lines)

    def _justifications(self, model: list[clingo.Symbol]) -> list[Justification]:
        ctl = clingo.Control(["--warn=none"])
        ctl.add("base", [], "".join(f"{a}.\n" for a in model) + self._just_text)
        ctl.ground([("base", [])])
        out: list[Justification] = []
        for sa in ctl.symbolic_atoms.by_signature("_just", 3):
            index, head, body = sa.symbol.arguments
            out.append(Justification(str(head), self.infos[index.number],
                                     tuple(_literal_text(b) for b in body.arguments)))
        return out


def _literal_text(sym: clingo.Symbol) -> str:
    if sym.type == clingo.SymbolType.Function and sym.name == "naf" and len(sym.arguments) == 1:
        return f"not {sym.arguments[0]}"
    return str(sym)


def _justify(index: int, rule: ast.AST) -> ast.AST | None:
    """``_just(index, H, (body terms)) :- H, body.`` for a rule with a plain atom head."""
    head = rule.head
    if head.ast_type != ast.ASTType.Literal or head.atom.ast_type != ast.ASTType.SymbolicAtom:
        return None
    loc = rule.location
    terms = []
    for lit in rule.body:
        if lit.ast_type != ast.ASTType.Literal or lit.atom.ast_type != ast.ASTType.SymbolicAtom:
            continue  # comparisons and aggregates constrain but are not facts to show
        term = lit.atom.symbol
        if lit.sign == ast.Sign.Negation:
            term = ast.Function(loc, "naf", [term], 0)
        terms.append(term)
    just = ast.Function(loc, "_just", [ast.SymbolicTerm(loc, clingo.Number(index)),
                                       head.atom.symbol, ast.Function(loc, "", terms, 0)], 0)
    new_head = ast.Literal(loc, ast.Sign.NoSign, ast.SymbolicAtom(just))
    return ast.Rule(loc, new_head, [ast.Literal(loc, ast.Sign.NoSign, head.atom), *rule.body])
