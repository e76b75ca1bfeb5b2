"""The study page's findings matrix, on the committed study data (read only): one row per
finding, a cell per model with a verdict per reading of Eq. 17, and every "not reproduced"
with its own footnote carrying the numbers of the full checklist."""

import re
from pathlib import Path

import pytest

from reports.study.data import Data
from reports.study.definition import READINGS, get_study
from reports.study.findings import finding_cells, findings_matrix

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def data():
    return Data(get_study("full"), ROOT / "reports" / "paper")


def test_every_not_reproduced_cell_has_a_footnote_with_its_numbers(data):
    cells = finding_cells(data)
    lines = findings_matrix(data)
    rows = [ln for ln in lines if ln.startswith("| ") and not ln.startswith("| finding")
            and "**" not in ln.split("|")[1] and ln.count("|") == 7]
    findings = {c["finding"] for c in cells}
    assert len(rows) == len(findings) == 11
    notes = {int(m.group(1)): m.group(2) for ln in lines
             if (m := re.match(r"\[(\d+)\] (.*?)\s*$", ln))}
    failed = [c for c in cells if c["verdict"] == "not reproduced"]
    assert len(notes) == len(failed) > 0
    assert sorted(notes) == list(range(1, len(failed) + 1))
    # each footnote is cited once in the matrix, and carries its cell's numbers
    cited = [int(n) for row in rows for n in re.findall(r"\*\*no\*\* \[(\d+)\]", row)]
    assert sorted(cited) == sorted(notes)
    for c in failed:
        assert any(text.startswith(c["who"] + ",") and text.endswith(c["numbers"])
                   for text in notes.values()), c


def test_a_cell_holds_one_verdict_per_reading_in_the_readings_order(data):
    cells = finding_cells(data)
    lines = findings_matrix(data)
    header = next(ln for ln in lines if ln.startswith("| finding |"))
    models = [h.strip() for h in header.strip("|").split("|")][1:]
    at = {(c["finding"], c["who"], c["reading"]): c["verdict"] for c in cells}
    for ln in lines:
        if not ln.startswith("| ") or ln.startswith(("| finding", "| reading")):
            continue
        parts = [p.strip() for p in ln.strip("|").split("|")]
        if len(parts) != len(models) + 1:
            continue
        finding = parts[0]
        for who, cell in zip(models, parts[1:]):
            said = [v.strip() for v in cell.split(" / ")]
            assert len(said) == len(READINGS)
            for reading, v in zip(READINGS, said):
                want = at.get((finding, who, reading))
                expected = ("-" if want is None else "yes" if want == "reproduced"
                            else "**no**")
                assert v.split(" [")[0] == expected, (finding, who, reading, v)
