"""docs/protocol.md carries the frame tables generated from the DBC, unchanged."""

from pathlib import Path

from hil_shared.protocol.doc import BEGIN, END, frame_tables


def test_protocol_doc_matches_dbc():
    text = (Path(__file__).resolve().parents[1] / "docs" / "protocol.md").read_text()
    start, end = text.index(BEGIN), text.index(END) + len(END)
    assert text[start:end] == frame_tables(), "regenerate with: python -m hil_shared.protocol.doc"
