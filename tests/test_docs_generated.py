"""Docs that quote the code are generated from it (hil.docs_gen); this test fails when a doc drifted."""

from __future__ import annotations

from hil import docs_gen


def test_every_generated_block_in_the_docs_equals_what_the_code_gives_now():
    names = {name for p in docs_gen.DOCS.glob("*.md") for name, _ in docs_gen.blocks(p.read_text())}
    # the reference figures of the C kit page and results.md, and the --hil-out help nightly.md quotes
    assert set(docs_gen.GENERATORS) <= names
    bad = docs_gen.stale()
    assert bad == [], "docs drifted from the code; run python -m hil.docs_gen:\n" + "\n".join(bad)


def test_a_changed_reference_figure_is_caught(tmp_path):
    doc = (docs_gen.DOCS / "c_dut_kit.md").read_text()
    (name, text), = [b for b in docs_gen.blocks(doc) if b[0] == "table1-1-pid-force-errors"]
    changed = text.replace(text.split(" ")[0], "488.92", 1) if not text.startswith("488.92") else "1.00 / 2.00 / 3.00 N"
    (tmp_path / "c_dut_kit.md").write_text(doc.replace(text, changed))
    (line,) = docs_gen.stale(tmp_path)
    assert "c_dut_kit.md: table1-1-pid-force-errors" in line and repr(changed) in line


def test_readmes_hil_conditions_line_says_what_the_catalog_holds():
    from hil_shared.conditions import PAPER_CONDITION_IDS, builtin_conditions

    ids = list(builtin_conditions())
    paper = [i for i in ids if i in PAPER_CONDITION_IDS]
    readings = [i for i in ids if i not in paper and any(i.startswith(p + "-") for p in PAPER_CONDITION_IDS)]
    families = {i.split("-")[0] for i in ids if i not in paper and i not in readings}
    readme = (docs_gen.DOCS.parent / "README.md").read_text()
    start = readme.index("    hil conditions ")
    comment = " ".join(part.split("#", 1)[1].strip() for part in readme[start:].splitlines()[:2])
    number = {2: "two", 6: "six"}
    assert (len(paper), len(readings)) == (6, 2)
    assert f"the paper's {number[len(paper)]}, {number[len(readings)]} other readings of contradictory captions" \
        in comment, comment
    assert families == {"sat", "step", "sweep"}, f"README's line names saturation, step and sweep: {families}"
    assert "saturation, step and sweep conditions, and yours" in comment
