"""The agent's growing ontology: new concepts become OWL classes in new versioned files.

The shipped ontology/hanging.owl is never written. Each new concept loads the newest version
(the shipped file if none was grown yet), adds the class with its defining expression, and
saves ``<dir>/hanging-grown-vNNNN.owl`` atomically (temporary file + os.replace), so a reader
never sees a half-written version and a crash leaves the previous versions intact.
"""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path

import owlready2 as owl

from services.reasoning import vocab as V
from services.reasoning.concepts import manchester_definition, owl_definition

_GROWN = re.compile(r"^hanging-grown-v(\d{4})\.owl$")


def shipped_ontology_path() -> Path:
    return Path(__file__).resolve().parents[2] / "ontology" / "hanging.owl"


class OntologyStore:
    def __init__(self, grown_dir: str | Path, shipped: str | Path | None = None) -> None:
        self.shipped = Path(shipped) if shipped else shipped_ontology_path()
        if not self.shipped.is_file():
            raise FileNotFoundError(f"shipped ontology not found: {self.shipped}")
        self.grown_dir = Path(grown_dir)

    def versions(self) -> list[tuple[int, Path]]:
        if not self.grown_dir.is_dir():
            return []
        found = [(int(m.group(1)), p) for p in self.grown_dir.iterdir()
                 if (m := _GROWN.match(p.name))]
        return sorted(found)

    def latest(self) -> Path:
        versions = self.versions()
        return versions[-1][1] if versions else self.shipped

    def load(self, path: str | Path | None = None) -> tuple[owl.World, owl.Ontology]:
        """A fresh World holding one version (default: the newest)."""
        world = owl.World()
        onto = world.get_ontology(Path(path or self.latest()).resolve().as_uri()).load()
        return world, onto

    def add_concept(self, concept: str, supportee_class: str, supporter_class: str) -> Path:
        """Add ``concept`` EquivalentTo its axiom (17) definition; return the file holding it.

        A concept already present returns the newest file without writing a new version.
        """
        if not re.fullmatch(r"[A-Z][A-Za-z0-9]*", concept):
            raise ValueError(f"concept name {concept!r} is not an OWL CamelCase class name")
        world, onto = self.load()
        try:
            if onto[concept] is not None:
                return self.latest()
            definition = owl_definition(onto, supportee_class, supporter_class)
            with onto:
                cls = owl.types.new_class(concept, (onto[V.OBJECT],))
                cls.equivalent_to.append(definition)
                cls.comment = [owl.locstr(
                    f"Functional part (axiom 17): the part of a {supportee_class} that plays the "
                    f"supportee role when a {supporter_class} supports it. Manchester: "
                    f"{manchester_definition(supportee_class, supporter_class)}", "en")]
            number = (self.versions()[-1][0] + 1) if self.versions() else 1
            onto.metadata.versionInfo = [f"{V.ONTOLOGY_VERSION}+grown.{number}"]
            out = self.grown_dir / f"hanging-grown-v{number:04d}.owl"
            save_atomic(onto, out)
            return out
        finally:
            world.close()


def save_atomic(onto: owl.Ontology, out: Path) -> None:
    """Save as RDF/XML so that ``out`` is either absent, the old file, or complete."""
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=".tmp-", suffix=".owl")
    os.close(fd)
    try:
        onto.save(file=tmp, format="rdfxml")
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
