"""Summary tables and the README block writer that compare.py and bench.py use."""

from mjredund.table import markdown_table, text_table, write_readme_block


def test_markdown_escapes_pipes_and_right_aligns_numbers():
    md = markdown_table(["method", "Σ|Δθ| rad"], [["ga", 13.2], ["ejm", None]]).splitlines()
    assert md[0] == "| method | Σ\\|Δθ\\| rad |"
    assert md[1] == "|---|---|"  # a column with a missing value is not all numbers
    assert md[2] == "| ga | 13.2 |" and md[3] == "| ejm | – |"
    assert markdown_table(["x"], [[1.5], [2]]).splitlines()[1] == "|---:|"


def test_text_table_pads_columns_and_spells_booleans():
    lines = text_table(["m", "v", "ok"], [["a", 1.25, True], ["bbb", 10.0, False]]).splitlines()
    assert lines[0] == "m       v  ok"
    assert lines[2] == "a    1.25  yes"
    assert lines[3] == "bbb    10  NO"


def test_readme_block_is_replaced_in_place_or_appended(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- t:start -->\nold\n<!-- t:end -->\nafter\n")
    write_readme_block(readme, "t", "new")
    assert readme.read_text() == "intro\n<!-- t:start -->\nnew\n<!-- t:end -->\nafter\n"
    write_readme_block(readme, "u", "more")
    assert readme.read_text().endswith("after\n\n<!-- u:start -->\nmore\n<!-- u:end -->\n")
