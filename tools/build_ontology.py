"""Build ontology/hanging.owl (RDF/XML) from services/reasoning/vocab.py with owlready2.

    .venv/bin/python tools/build_ontology.py [--out ontology/hanging.owl]

The .owl file is the shipped artifact; this script is how it is made. Names come from
vocab.py only. The axioms are the OWL-expressible part of sections 4-5 of the paper; rules that
need variables shared across branches (e.g. axiom 16) live in ontology/rules/*.lp.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import owlready2 as owl

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from services.reasoning import vocab as V  # noqa: E402
from services.reasoning.ontology_store import save_atomic  # noqa: E402


def build(world: owl.World) -> owl.Ontology:
    onto = world.get_ontology(V.ONTOLOGY_IRI)
    with onto:

        class alignedTo(owl.AnnotationProperty):  # noqa: N801 - OWL naming
            """IRI of the DOLCE+DnS Ultralite term this name is aligned to."""

        def cls(name: str, parent=owl.Thing, comment: str = ""):
            c = owl.types.new_class(name, (parent,))
            if comment:
                c.comment = [owl.locstr(comment, "en")]
            return c

        def prop(name: str, domain=None, range_=None, inverse: str | None = None,
                 parent=owl.ObjectProperty, extra=()):
            p = owl.types.new_class(name, (parent, *extra))
            if domain is not None:
                p.domain = [domain]
            if range_ is not None:
                p.range = [range_]
            if inverse:
                inv = owl.types.new_class(inverse, (owl.ObjectProperty,))
                p.inverse_property = inv
            return p

        # ---- Description & Situation (DUL names) ----
        Description = cls(V.DESCRIPTION, comment="A conceptualization: defines concepts/roles.")
        Situation = cls(V.SITUATION, comment="A configuration of entities that may satisfy a "
                        "description.")
        Concept = cls(V.CONCEPT)
        Role = cls(V.ROLE, Concept)
        prop(V.SATISFIES, Situation, Description, V.IS_SATISFIED_BY)
        prop(V.DEFINES, Description, Concept, V.IS_DEFINED_IN)
        prop(V.CLASSIFIES, Concept, None, V.IS_CLASSIFIED_BY)
        has_participant = prop(V.HAS_PARTICIPANT, Situation, None, V.IS_PARTICIPANT_IN)
        for name in V.DUL_ALIGNED:
            onto[name].alignedTo = [V.DUL_NS + name]
        owl.AllDisjoint([Description, Situation, Concept])

        # ---- naive physics ----
        Physical = cls(V.PHYSICAL_ENTITY, comment="Something that can exert or undergo forces.")
        Obj = cls(V.OBJECT, Physical, "A typical object: moved by forces, exerts force only "
                  "through contact.")
        Fixed = cls(V.FIXED, Physical, "Not moved by applied forces.")
        owl.AllDisjoint([Obj, Fixed])
        Floor = cls(V.FLOOR, Fixed, "Exerts gravity from a distance.")
        Force = cls(V.FORCE)
        Gravity = cls(V.GRAVITY, Force)
        Direction = cls(V.DIRECTION)
        owl.AllDisjoint([Physical, Force, Direction, Description, Situation, Concept])

        exerts = prop(V.EXERTS, Physical, Force, V.IS_EXERTED_BY)
        affects = prop(V.AFFECTS, Force, Physical, V.IS_AFFECTED_BY)
        has_direction = prop(V.HAS_DIRECTION, Force, Direction,
                             extra=(owl.FunctionalProperty,))
        has_part = prop(V.HAS_PART, Physical, Physical, V.IS_PART_OF)
        prop(V.BELOW, Physical, Physical, V.ABOVE)
        prop(V.MOVES_IN_DIRECTION, Physical, Direction)
        opposite = prop(V.OPPOSITE, Direction, Direction, extra=(owl.SymmetricProperty,))

        floor = Floor(V.THE_FLOOR)
        up = Direction(V.UP)
        down = Direction(V.DOWN)
        up.opposite = [down]
        owl.AllDifferent([up, down])

        # (1) a force that affects something is exerted by something.
        Force.is_a.append(owl.Not(affects.some(owl.Thing)) | onto[V.IS_EXERTED_BY].some(Physical))
        # (2) gravity is a force with direction down.
        Gravity.is_a.append(has_direction.value(down))
        # (3) every typical object is affected by a gravity exerted by the floor.
        Obj.is_a.append(onto[V.IS_AFFECTED_BY].some(
            Gravity & onto[V.IS_EXERTED_BY].value(floor)))
        # (8) typical objects have only typical parts.
        Obj.is_a.append(has_part.only(Obj))

        # ---- image schemas as descriptions with their necessary roles ----
        ImageSchema = cls(V.IMAGE_SCHEMA, Description)
        roles = {r: cls(r, Role) for r in dict.fromkeys(
            r for rs in V.SCHEMA_ROLES.values() for r in rs)}
        schemas = {s: cls(s, ImageSchema) for s in V.SCHEMAS}
        for s, rs in V.SCHEMA_ROLES.items():
            for r in rs:
                schemas[s].is_a.append(onto[V.DEFINES].some(roles[r]))
        # Transportation combines Movement and Support.
        schemas[V.TRANSPORTATION].comment = [owl.locstr(
            "A Movement of a supportee together with its Support.", "en")]
        sit = {}
        for s in V.SCHEMAS:
            sit[s] = cls(V.SITUATION_CLASS[s], Situation)
            sit[s].equivalent_to.append(Situation & onto[V.SATISFIES].some(schemas[s]))
        sit[V.TRANSPORTATION].is_a.extend([sit[V.MOVEMENT], sit[V.SUPPORT]])

        has_supporter = prop(V.HAS_SUPPORTER, parent=has_participant)
        has_supportee = prop(V.HAS_SUPPORTEE, parent=has_participant)
        prop(V.HAS_MOVER, parent=has_participant)
        # (12) a support situation has a supportee and a supporter.
        sit[V.SUPPORT].is_a.extend([has_supporter.some(Physical), has_supportee.some(Obj)])
        sit[V.CONTACT].is_a.append(has_participant.min(2, Physical))
        sit[V.MOVEMENT].is_a.append(onto[V.HAS_MOVER].some(Physical))

        # ---- object classes ----
        parents = {V.OBJECT: Obj, V.FIXED: Fixed}
        for name, parent in V.OBJECT_CLASSES.items():
            cls(name, parents[parent])
        # (keep the unused names referenced so linters see they are intended)
        del exerts, opposite, up, floor

    onto.metadata.versionInfo = [V.ONTOLOGY_VERSION]
    onto.metadata.comment = [owl.locstr(
        "Hanging around: image schemas (Description & Situation, aligned by name to DOLCE+DnS "
        "Ultralite) and a naive theory of support. Built by tools/build_ontology.py.", "en")]
    return onto


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "ontology" / "hanging.owl")
    args = ap.parse_args(argv)
    onto = build(owl.World())
    save_atomic(onto, args.out)
    print(f"wrote {args.out} (version {V.ONTOLOGY_VERSION})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
