"""The README's results table is the committed report's (issue 43): every cell equals the
100k cell of ``results/beyond/standard/<Task>.md`` for that method."""

import re
from pathlib import Path

from conftest import RESULTS

ROOT = Path(__file__).resolve().parents[1]
REPORT = RESULTS / "beyond" / "standard"


def table_rows(text: str) -> list[list[str]]:
    """The cells of every markdown table row in ``text`` (separator rows left out)."""
    rows = []
    for line in text.splitlines():
        if line.startswith("|") and not set(line) <= set("|-: "):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
    return rows


def report_cells(task: str, column: str = "eval return @ 100k") -> dict[str, str]:
    """Method -> its cell at ``column`` in the committed report of ``task``."""
    header, *rows = table_rows((REPORT / f"{task}.md").read_text().split("\n## ")[0])
    j = header.index(column)
    return {r[0]: r[j] for r in rows}


def test_the_readme_table_is_the_committed_report():
    readme = (ROOT / "README.md").read_text()
    block = re.search(r"<!-- results:standard -->\n(.*?)<!-- /results -->", readme, re.S)
    assert block, "README.md has no <!-- results:standard --> table"
    header, *rows = table_rows(block.group(1))
    tasks = header[1:]
    assert tasks == ["Hopper", "Walker2d", "HalfCheetah"]
    reports = {t: report_cells(t) for t in tasks}
    assert len(rows) >= 5
    for row in rows:
        method = re.match(r"`([^`]+)`", row[0]).group(1)  # the report's label, in backticks
        for task, cell in zip(tasks, row[1:], strict=True):
            assert cell == reports[task][method], (
                f"README says {method} on {task} is {cell}, the report {reports[task][method]}"
            )
