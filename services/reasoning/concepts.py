"""Axiom (17)'s functional-part concepts as OWL class expressions.

The paper's definition couples the hook of the Support with the hook of the Contact and of
``below`` (one variable, three places). OWL class expressions are tree-shaped, so the OWL
definition below is the closest tree-shaped approximation; the exact, coupled form is the rule
in ontology/rules/40_parts.lp, which is what the reasoner uses to classify instances.
"""

from __future__ import annotations

from services.reasoning import vocab as V


def manchester_definition(supportee_class: str, supporter_class: str) -> str:
    """Manchester syntax of ``<C>SuppBy<H>`` EquivalentTo."""
    c, h = supportee_class, supporter_class
    return (
        f"{V.OBJECT} and ({V.IS_PART_OF} some ({c} and ({V.IS_PARTICIPANT_IN} some "
        f"({V.SITUATION_CLASS[V.SUPPORT]} and ({V.HAS_SUPPORTER} some {h}))))) "
        f"and ({V.IS_PARTICIPANT_IN} some ({V.SITUATION_CLASS[V.CONTACT]} and "
        f"({V.HAS_PARTICIPANT} some {h}))) and ({V.ABOVE} some {h})"
    )


def owl_definition(onto, supportee_class: str, supporter_class: str):
    """The same expression built with owlready2 constructs in ``onto``."""
    c, h = onto[supportee_class], onto[supporter_class]
    if c is None or h is None:
        missing = supportee_class if c is None else supporter_class
        raise ValueError(f"class {missing!r} is not in the ontology")
    n = onto.__getitem__
    support_sit = n(V.SITUATION_CLASS[V.SUPPORT]) & n(V.HAS_SUPPORTER).some(h)
    contact_sit = n(V.SITUATION_CLASS[V.CONTACT]) & n(V.HAS_PARTICIPANT).some(h)
    return (n(V.OBJECT)
            & n(V.IS_PART_OF).some(c & n(V.IS_PARTICIPANT_IN).some(support_sit))
            & n(V.IS_PARTICIPANT_IN).some(contact_sit)
            & n(V.ABOVE).some(h))
