"""The reproduction report: a self-contained HTML page, a Markdown twin, figures, tables and a manifest.

Layout of the output folder::

    report.html            figures embedded as data:image/png;base64 (opens offline, no other files needed)
    report.md              the same text and tables, figures linked from figures/
    figures/<name>.png     every figure
    tables/<name>.csv      every table (raw numbers, shortest round-trip floats)
    tables/<name>.json     the same table as {"columns": [...], "rows": [{...}]}
    manifest.json          package version, git commit, configuration, seeds, wall time, executor

The report is only a renderer: it formats what the studies computed from the saved trials. Every file is
written atomically.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
import math
import subprocess
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..atomic import atomic_write_bytes, atomic_write_text


@dataclass
class Figure:
    name: str  # file stem, e.g. "fig5_step"
    title: str
    png: bytes
    caption: str = ""


@dataclass
class Table:
    name: str  # file stem, e.g. "table4_model_uncertainty"
    title: str
    columns: list[str]
    rows: list[dict[str, Any]]
    caption: str = ""
    formats: dict[str, str] = field(default_factory=dict)  # column -> format spec for display
    data_columns: list[str] = field(default_factory=list)  # written to the CSV and JSON only, not displayed

    @property
    def all_columns(self) -> list[str]:
        return [*self.columns, *(c for c in self.data_columns if c not in self.columns)]

    def cell(self, row: Mapping[str, Any], col: str) -> str:
        v = row.get(col, "")
        if isinstance(v, bool):
            return "yes" if v else "no"
        if isinstance(v, float):
            if not math.isfinite(v):
                return "n/a" if math.isnan(v) else ("inf" if v > 0 else "-inf")
            return format(v, self.formats.get(col, ".3g"))
        if v is None:
            return ""
        return str(v)


@dataclass
class Section:
    title: str
    paragraphs: list[str] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)


@dataclass
class Report:
    title: str
    intro: list[str]
    sections: list[Section]
    manifest: dict[str, Any]


def figure_png(fig: Any, dpi: int = 110) -> bytes:
    """Render a matplotlib figure to PNG bytes (no timestamps in the metadata) and close it."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def git_commit(cwd: Path | None = None) -> str | None:
    """The checkout's commit, or None when there is no git or no repository."""
    cwd = cwd or Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    sha = out.stdout.strip()
    return sha if out.returncode == 0 and len(sha) == 40 else None


def _csv_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else repr(v))
    return "" if v is None else str(v)


def table_csv(table: Table) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(table.all_columns)
    for r in table.rows:
        w.writerow([_csv_value(r.get(c)) for c in table.all_columns])
    return buf.getvalue()


def _json_safe(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, Mapping):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_json_safe(x) for x in v]
    return v


def table_json(table: Table) -> str:
    doc = {"name": table.name, "title": table.title, "caption": table.caption, "columns": table.all_columns,
           "rows": [{c: _json_safe(r.get(c)) for c in table.all_columns} for r in table.rows]}
    return json.dumps(doc, indent=1, sort_keys=False) + "\n"


_VERDICT_CSS = {"holds": "ok", "does not hold": "bad", "inconclusive": "mid", "not testable": "nt"}


def _html_table(t: Table) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in t.columns)
    body = []
    for r in t.rows:
        cells = []
        for c in t.columns:
            txt = html.escape(t.cell(r, c))
            cls = ""
            if txt in _VERDICT_CSS:
                cls = f' class="{_VERDICT_CSS[txt]}"'
            cells.append(f"<td{cls}>{txt}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    cap = f"<caption>{html.escape(t.title)}</caption>"
    note = f'<p class="note">{html.escape(t.caption)}</p>' if t.caption else ""
    return (f'<table id="{html.escape(t.name)}">{cap}<thead><tr>{head}</tr></thead>'
            f"<tbody>{''.join(body)}</tbody></table>{note}"
            f'<p class="files">data: tables/{html.escape(t.name)}.csv, tables/{html.escape(t.name)}.json</p>')


def _md_table(t: Table) -> str:
    def esc(s: str) -> str:
        return s.replace("|", "\\|").replace("\n", " ")

    lines = [f"**{esc(t.title)}**", "", "| " + " | ".join(esc(c) for c in t.columns) + " |",
             "|" + "---|" * len(t.columns)]
    for r in t.rows:
        lines.append("| " + " | ".join(esc(t.cell(r, c)) for c in t.columns) + " |")
    if t.caption:
        lines += ["", esc(t.caption)]
    lines += ["", f"Data: `tables/{t.name}.csv`, `tables/{t.name}.json`", ""]
    return "\n".join(lines)


_CSS = """body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:1em 0;font-size:.9em}
caption{font-weight:600;text-align:left;padding:.3em 0}
th,td{border:1px solid #bbb;padding:.25em .5em;text-align:right}th{background:#eee}
td:first-child,th:first-child{text-align:left}td.ok{background:#d9f2d9}td.bad{background:#f7d4d4}
td.mid{background:#f5ecc8}td.nt{background:#e4e4f4}
figure{margin:1em 0}img{max-width:100%}figcaption{font-size:.9em;color:#444}
p.note,p.files{font-size:.85em;color:#555}pre{background:#f4f4f4;padding:.5em;overflow:auto}"""


def render_html(report: Report) -> str:
    title = html.escape(report.title)
    parts = [f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>{title}'
             f"</title><style>{_CSS}</style></head><body><h1>{html.escape(report.title)}</h1>"]
    parts += [f"<p>{html.escape(p)}</p>" for p in report.intro]
    parts.append("<ul>" + "".join(f'<li><a href="#s{i}">{html.escape(s.title)}</a></li>'
                                  for i, s in enumerate(report.sections)) + "</ul>")
    for i, s in enumerate(report.sections):
        parts.append(f'<h2 id="s{i}">{html.escape(s.title)}</h2>')
        parts += [f"<p>{html.escape(p)}</p>" for p in s.paragraphs]
        for f in s.figures:
            b64 = base64.b64encode(f.png).decode("ascii")
            parts.append(f'<figure id="{html.escape(f.name)}"><img alt="{html.escape(f.title)}" '
                         f'src="data:image/png;base64,{b64}"><figcaption><b>{html.escape(f.title)}.</b> '
                         f"{html.escape(f.caption)} (figures/{html.escape(f.name)}.png)"
                         "</figcaption></figure>")
        parts += [_html_table(t) for t in s.tables]
    m = json.dumps(report.manifest, indent=1, default=str)
    if len(m) > 20000:
        m = m[:20000] + "\n... (see manifest.json)"
    parts.append(f"<h2>Manifest</h2><pre>{html.escape(m)}</pre></body></html>\n")
    return "\n".join(parts)


def render_md(report: Report) -> str:
    out = [f"# {report.title}", ""]
    for p in report.intro:
        out += [p, ""]
    for s in report.sections:
        out += [f"## {s.title}", ""]
        for p in s.paragraphs:
            out += [p, ""]
        for f in s.figures:
            out += [f"![{f.title}](figures/{f.name}.png)", "", f"*{f.title}.* {f.caption}", ""]
        out += [_md_table(t) for t in s.tables]
    out += ["See `manifest.json` for the full configuration, seeds and timings.", ""]
    return "\n".join(out)


def all_tables(report: Report) -> list[Table]:
    return [t for s in report.sections for t in s.tables]


def all_figures(report: Report) -> list[Figure]:
    return [f for s in report.sections for f in s.figures]


def write_report(report: Report, out: Path) -> dict[str, Path]:
    """Write every file of the report under ``out`` (atomically); returns the main paths."""
    out = Path(out)
    for kind, items in (("table", all_tables(report)), ("figure", all_figures(report))):
        names = [i.name for i in items]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"duplicate {kind} name(s): {', '.join(sorted(dup))}")
    for f in all_figures(report):
        atomic_write_bytes(out / "figures" / f"{f.name}.png", f.png)
    for t in all_tables(report):
        atomic_write_text(out / "tables" / f"{t.name}.csv", table_csv(t))
        atomic_write_text(out / "tables" / f"{t.name}.json", table_json(t))
    atomic_write_text(out / "report.md", render_md(report))
    atomic_write_text(out / "report.html", render_html(report))
    manifest = json.dumps(_json_safe(report.manifest), indent=1, default=str) + "\n"
    atomic_write_text(out / "manifest.json", manifest)
    return {"html": out / "report.html", "md": out / "report.md", "manifest": out / "manifest.json"}


def section_rows(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> list[dict[str, Any]]:
    """Keep only ``columns`` of each row, in order (helper for the studies)."""
    return [{c: r.get(c) for c in columns} for r in rows]


#: the claims table: displayed columns, then the data-only ones (tables/claims.csv and .json have all)
CLAIMS_COLUMNS = ["claim", "paper ref", "paper says", "params", "reading", "ours", "ci_low", "ci_high", "unit",
                  "verdict", "testable_if"]
CLAIMS_DATA_COLUMNS = ["comparison", "n", "method"]


def claims_section(claims: Sequence[Mapping[str, Any]]) -> Section:
    """The report's claims table with the paragraph that explains how its verdicts are reached."""
    from . import stats

    counts = {v: sum(r.get("verdict") == v for r in claims) for v in stats.VERDICTS}
    return Section(
        "Claims of the paper: do they hold in simulation?",
        [
            "Each claim of the paper, our measurement and the verdict, per parameter set: "
            + ", ".join(f"{n} {v}" for v, n in counts.items()) + ". The verdicts come from this run's trials; "
            "nothing was tuned toward the paper's numbers (the PID tuning minimises tracking RMSE on training "
            "seeds only).",
            "How a verdict is reached. Every controller and condition of a study runs on the same seeds (common "
            "random numbers), so a claim compares the per-seed differences: ci_low and ci_high are the "
            f"{stats.LEVEL:.0%} paired t interval of the mean difference (first named minus second, in the row's "
            "unit). The t interval is exact for normal differences and needs no resampling; a bootstrap "
            f"under-covers at the few seeds of a quick run. Below {stats.MIN_N} seeds there is no interval and the "
            "verdict is inconclusive; differences with zero variance give a zero-width interval. The comparison is "
            "better (the interval is wholly on the claimed side of 0), worse (wholly on the other side) or "
            "indistinguishable (it covers 0). A claim does not hold when the whole interval lies within ± a resolution "
            "(2 % of the reference value unless the row names another: no effect worth the name, even where the "
            "interval excludes 0) or when worse; it holds when better; otherwise it is inconclusive (more seeds "
            "would decide it). The resolution rule was made the default after a first version, on significance alone, "
            "let a 5 ms shorter recovery count as 'reduces the deviation'; wherever the significance-only rule gives "
            "another verdict, its row is shown beside the default one ('reading'). A claim over "
            "a family ('in every row', 'monotonically': consecutive rows) tests each member at the Bonferroni level "
            "and shows the weakest member's interval. A claim about the effect of a plant factor (drag, mass) is "
            "not testable when the whole range of the factor moves the result by less than the resolution: the "
            "model barely responds, so it can neither confirm nor refute the claim; such rows, and claims that "
            "need what this simulation does not model, say in 'testable_if' what would make them testable. "
            "Proportions (every seed converges) use the exact Clopper-Pearson interval, the ARPI ratio a seeded "
            "paired bootstrap. Where a reading of the paper, or a choice made after seeing a result, moves a "
            "verdict, both readings have a row ('reading').",
        ],
        tables=[Table("claims", "Claims table", list(CLAIMS_COLUMNS), list(claims),
                      "ci_low/ci_high: interval of the compared difference in the row's unit (empty where none "
                      "applies).", {"ci_low": ".3g", "ci_high": ".3g"}, list(CLAIMS_DATA_COLUMNS))],
    )
