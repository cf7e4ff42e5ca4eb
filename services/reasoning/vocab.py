"""Ontology names used by the reasoner and on the bus, as constants.

This module is the single source of names: ``tools/build_ontology.py`` builds
``ontology/hanging.owl`` from it, and ``tests/reasoning/test_ontology.py`` checks that every
constant here exists in the shipped file, so a typo or a stale ontology fails a test.
"""

from __future__ import annotations

import re

ONTOLOGY_IRI = "https://w3id.org/hanging-around/hanging.owl"
NS = ONTOLOGY_IRI + "#"
ONTOLOGY_VERSION = "0.1.0"

# DOLCE+DnS Ultralite, to which the Description & Situation pattern is aligned by name.
DUL_NS = "http://www.ontologydesignpatterns.org/ont/dul/DUL.owl#"

# --- Description & Situation pattern (names as in DUL) -----------------------------------
DESCRIPTION = "Description"
SITUATION = "Situation"
CONCEPT = "Concept"
ROLE = "Role"
SATISFIES = "satisfies"
IS_SATISFIED_BY = "isSatisfiedBy"
DEFINES = "defines"
IS_DEFINED_IN = "isDefinedIn"
CLASSIFIES = "classifies"
IS_CLASSIFIED_BY = "isClassifiedBy"
HAS_PARTICIPANT = "hasParticipant"
IS_PARTICIPANT_IN = "isParticipantIn"
DUL_ALIGNED = (
    DESCRIPTION, SITUATION, CONCEPT, ROLE, SATISFIES, IS_SATISFIED_BY, DEFINES, IS_DEFINED_IN,
    CLASSIFIES, IS_CLASSIFIED_BY, HAS_PARTICIPANT, IS_PARTICIPANT_IN,
)

# --- image schemas: Descriptions, their Situations and roles ------------------------------
IMAGE_SCHEMA = "ImageSchema"
CONTACT = "Contact"
SUPPORT = "Support"
MOVEMENT = "Movement"
TRANSPORTATION = "Transportation"
CONTAINMENT = "Containment"
SOURCE_PATH_GOAL = "SourcePathGoal"
SCHEMAS = (CONTACT, SUPPORT, MOVEMENT, TRANSPORTATION, CONTAINMENT, SOURCE_PATH_GOAL)

# A situation that satisfies schema X is an instance of XSituation.
SITUATION_CLASS = {s: s + "Situation" for s in SCHEMAS}

CONTACT_PARTICIPANT = "ContactParticipant"
SUPPORTER = "Supporter"
SUPPORTEE = "Supportee"
MOVER = "Mover"
CONTAINER = "Container"
CONTAINEE = "Containee"
SOURCE = "Source"
PATH = "Path"
DESTINATION = "Destination"
# The roles each schema defines (OWL: Schema SubClassOf defines some Role, per role).
SCHEMA_ROLES = {
    CONTACT: (CONTACT_PARTICIPANT,),
    SUPPORT: (SUPPORTER, SUPPORTEE),
    MOVEMENT: (MOVER,),
    TRANSPORTATION: (MOVER, SUPPORTER, SUPPORTEE),
    CONTAINMENT: (CONTAINER, CONTAINEE),
    SOURCE_PATH_GOAL: (MOVER, SOURCE, PATH, DESTINATION),
}
# Role-specific participation (the paper's suppee/supper), sub-properties of hasParticipant.
HAS_SUPPORTER = "hasSupporter"
HAS_SUPPORTEE = "hasSupportee"
HAS_MOVER = "hasMover"
ROLE_PROPERTY = {SUPPORTER: HAS_SUPPORTER, SUPPORTEE: HAS_SUPPORTEE, MOVER: HAS_MOVER}

# --- naive physics ------------------------------------------------------------------------
PHYSICAL_ENTITY = "PhysicalEntity"
OBJECT = "Object"  # "typical": moved by forces, exerts no force at a distance
FIXED = "Fixed"  # not moved by applied forces
FLOOR = "Floor"
FORCE = "Force"
GRAVITY = "Gravity"
DIRECTION = "Direction"
EXERTS = "exerts"
IS_EXERTED_BY = "isExertedBy"
AFFECTS = "affects"
IS_AFFECTED_BY = "isAffectedBy"
HAS_DIRECTION = "hasDirection"
HAS_PART = "hasPart"
IS_PART_OF = "isPartOf"
BELOW = "below"
ABOVE = "above"
MOVES_IN_DIRECTION = "movesInDirection"
OPPOSITE = "opposite"
# Individuals.
THE_FLOOR = "floor"
UP = "up"
DOWN = "down"

# --- object classes perception can report; value = the naive-physics parent ---------------
MUG = "Mug"
PAN = "Pan"
LADLE = "Ladle"
GRIPPER = "Gripper"
HOOK = "Hook"
PEG = "Peg"
RACK = "Rack"
TABLE = "Table"
WALL = "Wall"
OBJECT_CLASSES = {
    MUG: OBJECT,
    PAN: OBJECT,
    LADLE: OBJECT,
    # The gripper moves only by its own actuators, never because something pushes it: in the
    # naive theory that makes it Fixed (no gravity of its own to explain away).
    GRIPPER: FIXED,
    HOOK: FIXED,
    PEG: FIXED,
    RACK: FIXED,
    TABLE: FIXED,
    WALL: FIXED,
}

# Parent of each upper class (PhysicalEntity and the D&S classes hang off owl:Thing).
UPPER_CLASSES = {OBJECT: PHYSICAL_ENTITY, FIXED: PHYSICAL_ENTITY, FLOOR: FIXED}

CLASSES = (
    DESCRIPTION, SITUATION, CONCEPT, ROLE, IMAGE_SCHEMA, *SCHEMAS, *SITUATION_CLASS.values(),
    CONTACT_PARTICIPANT, SUPPORTER, SUPPORTEE, MOVER, CONTAINER, CONTAINEE, SOURCE, PATH,
    DESTINATION, PHYSICAL_ENTITY, OBJECT, FIXED, FLOOR, FORCE, GRAVITY, DIRECTION,
    *OBJECT_CLASSES,
)
OBJECT_PROPERTIES = (
    SATISFIES, IS_SATISFIED_BY, DEFINES, IS_DEFINED_IN, CLASSIFIES, IS_CLASSIFIED_BY,
    HAS_PARTICIPANT, IS_PARTICIPANT_IN, HAS_SUPPORTER, HAS_SUPPORTEE, HAS_MOVER, EXERTS,
    IS_EXERTED_BY, AFFECTS, IS_AFFECTED_BY, HAS_DIRECTION, HAS_PART, IS_PART_OF, BELOW, ABOVE,
    MOVES_IN_DIRECTION, OPPOSITE,
)
INDIVIDUALS = (THE_FLOOR, UP, DOWN)

# Perception predicates the reasoner accepts (Triple.predicate); negated forms are
# Triple(negated=True). "below" is optional evidence (e.g. from contact normals).
PERCEPTION_PREDICATES = ("contacts", "approaches", "departs", "stillness", "moves_down", "below")
QUERY_PREDICATES = ("contact", "relative_movement", "objects")

_ID = re.compile(r"^[a-z][a-z0-9_]*$")
_CAMEL = re.compile(r"^[A-Z][A-Za-z0-9]*$")


def concept_name(supportee_class: str, supporter_class: str) -> str:
    """Axiom (17)'s functional-part concept name, e.g. ("Mug", "Hook") -> "MugSuppByHook"."""
    return f"{supportee_class}SuppBy{supporter_class}"


def camel_class_name(name: str) -> str:
    """Perception's class_name ("mug", "beer_mug", "Mug") in ontology spelling ("Mug")."""
    if _CAMEL.match(name):
        return name
    if not _ID.match(name):
        raise ValueError(f"class name {name!r} is neither CamelCase nor snake_case")
    return "".join(part.capitalize() for part in name.split("_"))


def is_valid_object_id(object_id: str) -> bool:
    return bool(_ID.match(object_id))
