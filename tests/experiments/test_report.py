"""The report writer: self-contained HTML with every figure embedded, tables as CSV/JSON, manifest."""

from __future__ import annotations

import base64
import csv
import json
import re

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from sphere_mpc.experiments.report import (  # noqa: E402
    Figure,
    Report,
    Section,
    Table,
    figure_png,
    git_commit,
    write_report,
)


def _fig(i):
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, i])
    return Figure(name=f"fig{i}", title=f"Figure {i}", png=figure_png(fig), caption="c")


def test_report_files_embedded_figures_and_tables(tmp_path):
    rows = [{"condition": "baseline", "rmse": 1.234567891, "holds": True},
            {"condition": "a|b<x>", "rmse": float("nan"), "holds": False}]
    t = Table(name="table4_x", title="T", columns=["condition", "rmse", "holds"], rows=rows, caption="cap")
    rep = Report(title="R", intro=["intro <b>"], sections=[Section("S1", ["p"], [_fig(1), _fig(2)], [t]),
                                                           Section("S2", [], [_fig(3)], [])],
                 manifest={"version": "x", "seeds": [1, 2], "bad": float("inf")})
    write_report(rep, tmp_path)
    h = (tmp_path / "report.html").read_text()
    imgs = re.findall(r'<img[^>]+src="data:image/png;base64,([A-Za-z0-9+/=]+)"', h)
    assert len(imgs) == 3
    for i, b in enumerate(imgs, 1):
        data = base64.b64decode(b)
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        assert data == (tmp_path / "figures" / f"fig{i}.png").read_bytes()
    assert "intro &lt;b&gt;" in h and "a|b&lt;x&gt;" in h and "<td>1.23</td>" in h
    with open(tmp_path / "tables" / "table4_x.csv") as fh:
        got = list(csv.DictReader(fh))
    assert [r["condition"] for r in got] == ["baseline", "a|b<x>"]
    assert float(got[0]["rmse"]) == 1.234567891 and got[1]["rmse"] == "nan"
    j = json.loads((tmp_path / "tables" / "table4_x.json").read_text())
    assert j["rows"][1]["rmse"] is None and j["columns"] == ["condition", "rmse", "holds"]
    m = json.loads((tmp_path / "manifest.json").read_text())
    assert m["seeds"] == [1, 2] and m["bad"] is None
    md = (tmp_path / "report.md").read_text()
    assert "![Figure 3](figures/fig3.png)" in md and "a\\|b<x>" in md
    assert not list(tmp_path.rglob("*.tmp"))


def test_git_commit_tolerates_absence(tmp_path):
    assert git_commit(tmp_path) is None
    sha = git_commit()
    assert sha is None or re.fullmatch(r"[0-9a-f]{40}", sha)


def test_claims_table_shows_interval_verdict_and_reading_and_keeps_the_rest_in_the_data(tmp_path):
    from sphere_mpc.experiments.report import CLAIMS_DATA_COLUMNS, claims_section

    row = {"claim": "A beats B", "paper ref": "Fig. 5", "paper says": "yes", "params": "p", "reading": "r1",
           "ours": "x", "ci_low": -0.5, "ci_high": -0.25, "unit": "°", "verdict": "holds", "testable_if": "",
           "comparison": "better", "n": 6, "method": "paired t"}
    nt = {**row, "claim": "C", "verdict": "not testable", "ci_low": None, "ci_high": None, "testable_if": "a model"}
    sec = claims_section([row, nt])
    assert "1 holds" in sec.paragraphs[0] and "1 not testable" in sec.paragraphs[0]
    assert "paired t interval" in sec.paragraphs[1]  # the method, in one paragraph
    write_report(Report("t", [], [sec], {}), tmp_path)
    html = (tmp_path / "report.html").read_text()
    head = re.search(r'<table id="claims">.*?</thead>', html).group(0)
    for col in ("reading", "ci_low", "ci_high", "verdict", "testable_if"):
        assert f"<th>{col}</th>" in head
    assert all(f"<th>{c}</th>" not in head for c in CLAIMS_DATA_COLUMNS)  # data only
    assert '<td class="ok">holds</td>' in html and '<td class="nt">not testable</td>' in html
    doc = json.loads((tmp_path / "tables" / "claims.json").read_text())
    assert doc["rows"][0]["n"] == 6 and doc["rows"][0]["method"] == "paired t"
    assert doc["rows"][1]["ci_low"] is None and doc["rows"][0]["ci_high"] == -0.25
    with open(tmp_path / "tables" / "claims.csv") as fh:
        assert list(csv.DictReader(fh))[0]["comparison"] == "better"
