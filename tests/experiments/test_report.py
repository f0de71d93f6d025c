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
