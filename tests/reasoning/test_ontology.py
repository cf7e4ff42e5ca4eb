"""The shipped ontology: loads, is consistent, and holds every name the reasoner uses."""

import shutil
import subprocess
import sys
from pathlib import Path

import owlready2 as owl
import pytest

from services.reasoning import vocab as V
from services.reasoning.ontology_store import shipped_ontology_path

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def onto():
    world = owl.World()
    yield world.get_ontology(shipped_ontology_path().as_uri()).load()
    world.close()


def test_loads_with_version_info(onto):
    assert onto.base_iri == V.NS
    assert onto.metadata.versionInfo == [V.ONTOLOGY_VERSION]


@pytest.mark.parametrize("name", V.CLASSES)
def test_every_class_constant_exists(onto, name):
    assert isinstance(onto[name], owl.ThingClass), name


@pytest.mark.parametrize("name", V.OBJECT_PROPERTIES)
def test_every_property_constant_exists(onto, name):
    assert isinstance(onto[name], owl.ObjectPropertyClass), name


@pytest.mark.parametrize("name", V.INDIVIDUALS)
def test_every_individual_constant_exists(onto, name):
    assert isinstance(onto[name], owl.Thing), name


def test_a_typo_would_fail(onto):
    assert onto["Suport"] is None  # the lookup used above really can fail


def test_naive_physics_and_dns_structure(onto):
    assert onto[V.FIXED] in onto[V.FLOOR].ancestors()
    assert onto[V.OBJECT] in onto[V.MUG].ancestors()
    assert onto[V.FIXED] in onto[V.HOOK].ancestors()
    assert onto[V.DESCRIPTION] in onto[V.SUPPORT].ancestors()
    assert onto[V.ROLE] in onto[V.SUPPORTER].ancestors()
    assert onto[V.DOWN] in onto[V.UP].opposite
    assert onto[V.THE_FLOOR] in onto[V.FLOOR].instances()
    assert any(isinstance(d, owl.AllDisjoint) and onto[V.OBJECT] in d.entities
               and onto[V.FIXED] in d.entities for d in onto.disjoints())
    # Support defines its two necessary roles
    defined = {str(r.value) for r in onto[V.SUPPORT].is_a if isinstance(r, owl.Restriction)}
    assert {str(onto[V.SUPPORTER]), str(onto[V.SUPPORTEE])} <= defined
    aligned = onto[V.SATISFIES].alignedTo
    assert aligned == [V.DUL_NS + V.SATISFIES]


def test_shipped_file_is_what_the_build_script_makes(tmp_path):
    out = tmp_path / "hanging.owl"
    subprocess.run([sys.executable, str(ROOT / "tools" / "build_ontology.py"), "--out",
                    str(out)], check=True, capture_output=True)
    # owlready2 writes anonymous class expressions in varying order: compare the lines as a
    # multiset, which still catches any added, removed or changed axiom.
    built = sorted(out.read_text().splitlines())
    shipped = sorted(shipped_ontology_path().read_text().splitlines())
    assert built == shipped, "ontology/hanging.owl is stale: run tools/build_ontology.py"


@pytest.mark.java
def test_consistent_with_hermit(onto):
    if shutil.which("java") is None:
        pytest.skip("no java on PATH (HermiT needs Java 17)")
    owl.JAVA_EXE = "java"
    world = onto.world
    with onto:
        owl.sync_reasoner_hermit(world, infer_property_values=False, debug=0)
    assert list(world.inconsistent_classes()) == []


def test_situation_schemas_and_roles_on_the_bus_exist(onto):
    from services.reasoning.core import SCHEMA_OF_TERM

    for schema, roles in SCHEMA_OF_TERM.values():
        assert isinstance(onto[schema], owl.ThingClass), schema
        assert isinstance(onto[V.SITUATION_CLASS[schema]], owl.ThingClass)
        for role in roles:
            assert onto[V.ROLE] in onto[role].ancestors(), role
