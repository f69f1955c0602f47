"""docs/architecture.md stays true: every file and folder it names exists, and every renderer and field kind
the code registers is in it."""

from __future__ import annotations

import re

from fieldscope.fields import SAMPLERS
from fieldscope.render import renderers

from .conftest import ROOT

DOC = ROOT / "docs" / "architecture.md"
PACKAGE = ROOT / "src" / "fieldscope"


def _named_paths(text: str) -> set[str]:
    return {m for m in re.findall(r"[\w./-]+(?:\.py|\.md|/)(?=[\s`),:;]|$)", text) if "<" not in m}


def test_every_path_the_architecture_names_exists():
    text = DOC.read_text()
    missing = []
    for name in sorted(_named_paths(text)):
        name = name.lstrip("./")
        candidates = [PACKAGE / name, ROOT / name, ROOT / "src" / name, ROOT.parent / "shared" / name]
        # The package map names files under their folder's line: a bare name must exist in some subpackage.
        nested = "/" not in name.rstrip("/") and any(PACKAGE.rglob(name.rstrip("/")))
        if name.startswith(("http", "shared/")) or nested or any(p.exists() for p in candidates):
            continue
        missing.append(name)
    assert not missing, f"docs/architecture.md names files that do not exist: {missing}"


def test_every_renderer_module_and_field_kind_is_in_the_architecture():
    text = DOC.read_text()
    modules = {r.prepare.__module__.rsplit(".", 1)[-1] for r in renderers.REGISTRY.values()}
    assert all(m in text for m in modules), sorted(m for m in modules if m not in text)
    assert all(f"{kind}.py" in text for kind, _ in SAMPLERS)
