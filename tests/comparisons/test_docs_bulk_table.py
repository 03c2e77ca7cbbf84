"""docs/model.md's bulk table is the code's output, number for number."""

import re
from pathlib import Path

from pbd_vs_fem.comparisons.studies import bulk


def test_the_documented_bulk_table_is_recomputed():
    doc = (Path(__file__).resolve().parents[2] / "docs" / "model.md").read_text()
    table = re.search(r"<!-- bulk-table -->\n(.*?)<!-- /bulk-table -->", doc, re.S).group(1)
    assert table == bulk.bulk_table_markdown(bulk.bulk_table())
