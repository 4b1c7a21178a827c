"""Docs that quote the code are generated from it (hil.docs_gen); this test fails when a doc drifted."""

from __future__ import annotations

from hil import docs_gen


def test_every_generated_block_in_the_docs_equals_what_the_code_gives_now():
    names = {name for p in docs_gen.DOCS.glob("*.md") for name, _ in docs_gen.blocks(p.read_text())}
    assert "table1-1-pid-force-errors" in names  # the C kit's reference figures are generated, not typed
    bad = docs_gen.stale()
    assert bad == [], "docs drifted from the code; run python -m hil.docs_gen:\n" + "\n".join(bad)


def test_a_changed_reference_figure_is_caught(tmp_path):
    doc = (docs_gen.DOCS / "c_dut_kit.md").read_text()
    (name, text), = [b for b in docs_gen.blocks(doc) if b[0] == "table1-1-pid-force-errors"]
    changed = text.replace(text.split(" ")[0], "488.92", 1) if not text.startswith("488.92") else "1.00 / 2.00 / 3.00 N"
    (tmp_path / "c_dut_kit.md").write_text(doc.replace(text, changed))
    (line,) = docs_gen.stale(tmp_path)
    assert "c_dut_kit.md: table1-1-pid-force-errors" in line and repr(changed) in line
