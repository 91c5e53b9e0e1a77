"""Results that regenerate: the README and the documentation's pages hold every committed
record verbatim, and a rerun of ``compare --quick`` writes its committed record again
(slow); the README stays a short front door, and the pages build as a site."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from baselines import record
from baselines.cli import main

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"


def test_the_readme_and_the_docs_hold_every_record_verbatim():
    named = set()
    for doc in record.documents(ROOT):
        for path, body in record.blocks(doc.read_text()):
            assert (ROOT / path).is_file(), f"{doc.name} names {path}, which does not exist"
            assert body == (ROOT / path).read_text(), (
                f"{doc.relative_to(ROOT)}'s block of {path} differs from the file: "
                "python -m baselines.record README.md docs/*.md")
            named.add(path)
    assert named, "neither the README nor docs/*.md has a record block"
    for file in RESULTS.glob("*.md"):
        assert str(file.relative_to(ROOT)) in named, \
            f"{file.name} is in no block of README.md or docs/*.md"


# The README's quick start, byte for byte: CI runs the second line (.ci/run).
QUICK_START = (
    'pip install torch==2.13.0 && pip install ".[rl,plots]" && nbt-bench compare'
    '        # install, run the benchmark',
    'pip install torch==2.13.0 && pip install ".[test,rl,zoo,plots,video,dm,ray,clients]" && pytest'
    '      # install, run the tests',
)


def test_the_readme_is_a_short_front_door_with_the_quick_start():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 250, len(readme.splitlines())
    quick = readme.split("\n## Quick start\n", 1)[1].split("\n## ", 1)[0]
    lines = quick.splitlines()
    for command in QUICK_START:
        assert command in lines, command
    assert QUICK_START[1].split("  ")[0] in (ROOT / ".ci" / "run").read_text()
    # Every link stays inside the repository and names a file there.
    for target in re.findall(r"\]\(([^)\s]+)\)", readme):
        assert not target.startswith(("../", "/", "http:", "https:")), target
        assert (ROOT / target.split("#")[0]).exists(), target


# Where a page says how long the compare record took, it quotes the run that wrote
# baselines/reference/protocol.json: its seconds, minutes, processes and commit.
WALL = re.compile(r"took (\d+\.\d) minutes[^(]*\((\d+) s on (\d+) processes at commit "
                  r"([0-9a-f]{7}), the `wall_s` of `baselines/reference/protocol\.json`")


def test_the_pages_quote_the_compare_records_own_wall_time():
    protocol = json.loads((ROOT / "baselines" / "reference" / "protocol.json").read_text())
    quoted = []
    for doc in (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))):
        text = " ".join(doc.read_text().split())
        found = WALL.findall(text)
        assert len(found) == text.count("`wall_s` of `baselines/reference/protocol.json`"), (
            f"{doc.name} quotes protocol.json's wall_s in another form than WALL reads")
        for minutes, seconds, workers, commit in found:
            assert (float(minutes), int(seconds), int(workers)) == (
                round(protocol["wall_s"] / 60, 1), round(protocol["wall_s"]),
                protocol["workers"]), (doc.name, protocol["wall_s"], protocol["workers"])
            assert protocol["commit"].startswith(commit), (doc.name, commit)
            quoted.append(doc.name)
    assert {"README.md", "index.md", "comparators.md"} <= set(quoted), quoted


def test_the_docs_build_strictly_with_mkdocs(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings")
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict",
                           "--site-dir", str(tmp_path / "site")], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    out = done.stdout + done.stderr
    assert done.returncode == 0, out[-3000:]
    assert (tmp_path / "site" / "api" / "index.html").is_file(), out[-3000:]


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
    # Several files at once, each with its own blocks.
    a, b = tmp_path / "a.md", tmp_path / "b.md"
    a.write_text("<!-- record: r.md -->\n<!-- /record -->\n")
    b.write_text("b\n<!-- record: r.md -->\nstale\n<!-- /record -->\n")
    assert record.sync_all([a, b], tmp_path) == {str(a): ["r.md"], str(b): ["r.md"]}
    assert record.blocks(a.read_text()) == record.blocks(b.read_text()) == \
        [("r.md", "| a |\n|---|\n| 1 |\n")]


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
    from baselines.jobs import evaluate
    if evaluate.protocol().get("cpu_class") != evaluate.cpu_class():
        # The records were made on another CPU class (the shipped reference's, made in the
        # same run of regenerate.sh): its rounding moves the screwdriver's and the mugs'
        # episodes, not the door's (tests/test_evaluate.py), so the door's rows are read.
        def body(text):
            return [line for line in text.splitlines() if line.startswith("| DoorHandle-v0")]
    assert body(fresh) == body(committed)
