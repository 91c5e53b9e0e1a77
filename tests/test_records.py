"""Results that regenerate: the README holds every committed record verbatim, and a rerun
of ``compare --quick`` writes its committed record again (slow)."""

from pathlib import Path

import pytest

from baselines import record
from baselines.cli import main

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"


def test_the_readme_holds_every_record_verbatim():
    found = record.blocks((ROOT / "README.md").read_text())
    assert found, "the README has no record blocks"
    for path, body in found:
        assert (ROOT / path).is_file(), path
        assert body == (ROOT / path).read_text(), \
            f"README's block of {path} differs from the file: python -m baselines.record"
    named = {p for p, _ in found}
    for file in RESULTS.glob("*.md"):
        assert str(file.relative_to(ROOT)) in named, f"{file.name} is not in the README"


def test_sync_copies_records_into_their_blocks_and_names_a_missing_one(tmp_path):
    (tmp_path / "r.md").write_text("| a |\n|---|\n| 1 |\n")
    doc = tmp_path / "doc.md"
    doc.write_text("x\n<!-- record: r.md -->\nold\n<!-- /record -->\ny\n")
    assert record.sync(doc, tmp_path) == ["r.md"]
    assert doc.read_text() == "x\n<!-- record: r.md -->\n| a |\n|---|\n| 1 |\n<!-- /record -->\ny\n"
    doc.write_text("<!-- record: gone.md -->\n<!-- /record -->\n")
    with pytest.raises(ValueError, match="gone.md"):
        record.sync(doc, tmp_path)
    assert main(["compare", "--quick", "--record", str(tmp_path / "x.txt")]) == 2


@pytest.mark.slow
def test_compare_quick_writes_its_committed_record_again(tmp_path):
    committed = (RESULTS / "compare-quick.md").read_text()
    assert main(["compare", "--quick", "--out", str(tmp_path / "out"),
                 "--record", str(tmp_path / "compare-quick.md")]) == 0
    fresh = (tmp_path / "compare-quick.md").read_text()
    # Everything but the provenance line (the commit and the machine) and the command's
    # paths, byte for byte.
    def body(text):
        return record.without_provenance(text).split("\n", 1)[1]
    assert body(fresh) == body(committed)
