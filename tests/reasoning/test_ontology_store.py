"""Grown ontology versions: new concept classes, atomic versioned files, reloadable."""

import owlready2 as owl
import pytest

from hanging.schema import Triple, TripleBatch
from services.reasoning.core import Reasoner
from services.reasoning.ontology_store import OntologyStore, shipped_ontology_path


def test_concept_from_the_reasoner_is_saved_as_a_new_version(tmp_path):
    shipped_before = shipped_ontology_path().read_bytes()
    r = Reasoner()
    seen = (Triple("contacts", "mug_1", "hook_1"), Triple("stillness", "mug_1", "floor"))
    outs = [r.step(TripleBatch(i, 0.1 * i, i, seen), 0.1 * i) for i in range(3)]
    (event,) = outs[-1].concepts  # its Support seen three iterations running
    store = OntologyStore(tmp_path / "onto")
    path = store.add_concept(event.concept, event.supportee_class, event.supporter_class)
    assert path.name == "hanging-grown-v0001.owl"
    # the same concept again writes nothing new
    assert store.add_concept("MugSuppByHook", "Mug", "Hook") == path
    p2 = store.add_concept("PanSuppByHook", "Pan", "Hook")
    assert p2.name == "hanging-grown-v0002.owl"
    assert shipped_ontology_path().read_bytes() == shipped_before
    assert not list((tmp_path / "onto").glob(".tmp-*"))

    world = owl.World()
    onto = world.get_ontology(p2.as_uri()).load()
    mug_part = onto["MugSuppByHook"]
    assert mug_part is not None and onto["PanSuppByHook"] is not None
    (definition,) = mug_part.equivalent_to
    text = str(definition)
    assert "isPartOf" in text and "Mug" in text and "above" in text and "Hook" in text
    assert onto.metadata.versionInfo == ["0.1.0+grown.2"]
    # the first version does not have the second concept
    w1 = owl.World()
    assert w1.get_ontology(path.as_uri()).load()["PanSuppByHook"] is None


def test_bad_concepts_are_rejected(tmp_path):
    store = OntologyStore(tmp_path)
    with pytest.raises(ValueError, match="Teapot"):
        store.add_concept("MugSuppByTeapot", "Mug", "Teapot")
    with pytest.raises(ValueError, match="CamelCase"):
        store.add_concept("mug supp", "Mug", "Hook")
    assert store.versions() == []


@pytest.mark.java
def test_grown_ontology_is_consistent_with_hermit(tmp_path):
    import shutil

    if shutil.which("java") is None:
        pytest.skip("no java")
    store = OntologyStore(tmp_path)
    path = store.add_concept("MugSuppByHook", "Mug", "Hook")
    world = owl.World()
    onto = world.get_ontology(path.as_uri()).load()
    owl.JAVA_EXE = "java"
    with onto:
        owl.sync_reasoner_hermit(world, debug=0)
    assert list(world.inconsistent_classes()) == []
