from pathlib import Path

from animrecon.io.schemas import markdown

DOC = Path(__file__).resolve().parents[1] / "docs" / "artifacts.md"


def test_artifacts_doc_is_in_step_with_the_schemas():
    assert DOC.read_text() == markdown(), "regenerate: python -m animrecon.io.schemas > docs/artifacts.md"
