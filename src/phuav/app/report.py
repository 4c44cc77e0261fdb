"""A run's folder as one self-contained HTML page: ``phuav report DIR``.

The page (``DIR/report.html``) embeds every figure of the folder as a
``data:`` URI and inlines its style and script, so it can be mailed, archived
or opened offline: it references no file, font or script outside itself.  It
shows why the run ended, the summary of ``metadata.json``, the figures, the
scenario that produced the run (as TOML, ready for ``phuav run FILE.toml``),
the package version and a legend of the columns of ``log.csv``.

A small inline script records, once the page has loaded, how many images
decoded (``<body data-images-ok="N/M">``) and any script error
(``data-errors``); the test suite reads these back from headless Chromium.
"""

from __future__ import annotations

import base64
import csv
import html
import json
import math
import re
from pathlib import Path

__all__ = ["write_report", "to_toml"]

# figures in the order a reader wants them; any other image follows, by name
_FIGURE_ORDER = ["overview", "fig5_force_pwm", "fig7_pwm_roll", "energy", "animation", "limits"]
_FIGURE_CAPTIONS = {
    "overview": "Position and attitude against the set-point (dashed), rotor thrusts with "
    "their limits, commanded PWM, closed-loop energy.",
    "fig5_force_pwm": "Wall push, analogue of the paper's Fig. 5: measured normal force (top) "
    "and commanded PWM of each rotor (bottom).",
    "fig7_pwm_roll": "Tilted hover, analogue of the paper's Fig. 7: commanded PWM, roll and "
    "position against their set-points.",
    "energy": "Energy terms of the closed loop and the residual of its energy balance.",
    "animation": "3D animation of the vehicle: body frame, rotors, end-effector, desired "
    "frame (dashed) and trace.",
}
_MIME = {".png": "image/png", ".gif": "image/gif"}
# larger images (a long animation) are named but not embedded: the page stays light
MAX_EMBED_BYTES = 16 * 2**20

# labels of the summary's known keys; other keys are spelt out from their names
_SUMMARY_LABELS = {
    "settling_time_s": ("settling time", "s"),
    "max_position_error_m": ("max position error", "m"),
    "final_position_error_m": ("final position error", "m"),
    "max_attitude_error_deg": ("max attitude error", "deg"),
    "max_force_normal_N": ("max normal contact force", "N"),
    "time_saturated_s": ("time at a thrust limit, per rotor", "s"),
    "energy_balance_residual_J": ("energy-balance residual, max |·|", "J"),
    "energy_balance_relative": ("energy-balance residual / max |H_cl|", ""),
}
_UNITS = {"s": "s", "m": "m", "deg": "deg", "N": "N", "J": "J", "Nm": "N m", "Hz": "Hz"}

_CSS = """
:root { --fg: #1d1f21; --muted: #5f6368; --line: #d8dadd; --bg: #fff; --code: #f5f6f7;
  --ok: #1b7f3b; --bad: #b3261e; }
* { box-sizing: border-box; }
body { margin: 0 auto; max-width: 980px; padding: 24px 20px 60px; color: var(--fg);
  background: var(--bg); font: 15px/1.5 system-ui, -apple-system, "Segoe UI", Roboto,
  "Helvetica Neue", Arial, sans-serif; }
h1 { font-size: 1.6em; margin: 0 0 4px; }
h2 { font-size: 1.2em; margin: 32px 0 8px; padding-bottom: 4px;
  border-bottom: 1px solid var(--line); }
p.sub { color: var(--muted); margin: 0 0 16px; }
.status { display: inline-block; padding: 6px 12px; border-radius: 6px; font-weight: 600;
  border: 1px solid currentColor; }
.status.ok { color: var(--ok); } .status.bad { color: var(--bad); }
table { border-collapse: collapse; width: 100%; font-size: 0.95em; }
th, td { text-align: left; vertical-align: top; padding: 5px 10px;
  border-bottom: 1px solid var(--line); }
th { font-weight: 600; white-space: nowrap; width: 32%; }
td.num { font-variant-numeric: tabular-nums; }
table.paper th { white-space: normal; width: auto; }
table.paper tr:first-child th { color: var(--muted); }
code, pre { font: 0.9em/1.45 ui-monospace, SFMono-Regular, Menlo, Consolas, monospace; }
pre { background: var(--code); padding: 12px 14px; border-radius: 6px; overflow-x: auto; }
figure { margin: 20px 0; } figure img { max-width: 100%; height: auto;
  border: 1px solid var(--line); border-radius: 4px; }
figcaption { color: var(--muted); font-size: 0.9em; margin-top: 4px; }
nav a { margin-right: 14px; color: inherit; }
footer { margin-top: 40px; color: var(--muted); font-size: 0.85em; }
"""

# records script errors and, on load, how many images decoded (read by the tests)
_SCRIPT = """
(function () {
  var errors = [];
  function note(msg) {
    errors.push(String(msg));
    if (document.body) { document.body.dataset.errors = JSON.stringify(errors); }
  }
  window.addEventListener('error', function (e) {
    var what = e.target && e.target !== window && e.target.tagName
      ? 'failed to load ' + e.target.tagName.toLowerCase() : (e.message || 'error');
    note(what);
  }, true);
  window.addEventListener('unhandledrejection', function (e) { note('rejection: ' + e.reason); });
  window.addEventListener('load', function () {
    var imgs = document.images, ok = 0;
    for (var i = 0; i < imgs.length; i++) {
      if (imgs[i].complete && imgs[i].naturalWidth > 0) { ok++; }
    }
    document.body.dataset.errors = JSON.stringify(errors);
    document.body.dataset.imagesOk = ok + '/' + imgs.length;
  });
})();
"""


# ------------------------------------------------------------------ the page
def write_report(run_dir, *, out=None) -> Path:
    """Write ``report.html``, a self-contained page of a folder written by ``phuav run``.

    Parameters
    ----------
    run_dir : str or Path
        The run's folder: it must hold ``log.csv`` and ``metadata.json``
        (``Result.save``); every ``.png`` and ``.gif`` in it is embedded (but
        for those larger than :data:`MAX_EMBED_BYTES`, which are only named).
    out : str or Path, optional
        Where to write the page; default ``run_dir/report.html``.

    Returns
    -------
    Path
        The page written.

    Raises
    ------
    FileNotFoundError
        If the folder, its ``log.csv`` or its ``metadata.json`` is missing.
    ValueError
        If ``metadata.json`` is not valid JSON, or a file it lists (with its
        size and SHA-256) is missing or differs: a run cut short or files mixed
        from two runs.
    """
    d = Path(run_dir)
    if not d.is_dir():
        raise FileNotFoundError(
            f"{d}: no such folder; run `phuav run NAME --out {d}` first to create it"
        )
    missing = [n for n in ("log.csv", "metadata.json") if not (d / n).is_file()]
    if missing:
        raise FileNotFoundError(
            f"{d}: no {' or '.join(missing)} in this folder; "
            f"run `phuav run NAME --out {d}` first to write the run's log"
        )
    try:
        meta = json.loads((d / "metadata.json").read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise ValueError(f"{d / 'metadata.json'}: not valid JSON ({e})") from None
    from phuav.sim.results import check_files

    check_files(d, meta)  # the log is the one this metadata was written with
    columns, n_rows, t_span = _read_log(d / "log.csv")
    images = _images(d)
    page = _page(d, meta, columns, n_rows, t_span, images)
    path = Path(out) if out is not None else d / "report.html"
    path.write_text(page, encoding="utf-8")
    return path


def _page(d, meta, columns, n_rows, t_span, images) -> str:
    from phuav import __version__

    e = html.escape
    scenario = meta.get("scenario")
    summary = meta.get("summary") or {}
    name = meta.get("scenario_name") or (scenario or {}).get("name") or d.name
    description = (scenario or {}).get("description", "")
    reason = summary.get("reason") or meta.get("status") or "not recorded"
    ok = str(meta.get("status", "")).startswith("finished") or reason.startswith("finished")
    version = meta.get("phuav_version", "unknown")

    parts = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>phuav report: {e(name)}</title>",
        f"<style>{_CSS}</style>",
        f"<script>{_SCRIPT}</script>",
        "</head>",
        "<body>",
        f"<h1>{e(name)}</h1>",
        f'<p class="sub">{e(description)}</p>' if description else "",
        '<nav><a href="#summary">Summary</a>'
        + ('<a href="#paper">Paper</a>' if meta.get("paper") else "")
        + '<a href="#figures">Figures</a>'
        '<a href="#scenario">Scenario</a><a href="#columns">Log columns</a></nav>',
        '<h2 id="summary">Why the run ended</h2>',
        f'<p><span class="status {"ok" if ok else "bad"}">{e(reason)}</span></p>',
        "<h2>Summary</h2>",
        _table(_summary_rows(summary)) if summary else "<p>No summary in metadata.json.</p>",
        _paper_block(meta.get("paper")),
        _warnings_block(meta.get("warnings")),
        "<h2>Run</h2>",
        _table(_run_rows(meta, d, n_rows, t_span, version, __version__)),
        _provenance_block(meta.get("provenance")),
        '<h2 id="figures">Figures</h2>',
        "".join(_figure(p, mime, data) for p, mime, data in images)
        or f"<p>No figures in {e(str(d))} (the run was made with <code>--no-plots</code>).</p>",
        '<h2 id="scenario">Scenario</h2>',
    ]
    if scenario is None:
        parts.append("<p>The scenario was not recorded in metadata.json.</p>")
    else:
        parts += [
            "<p>The scenario that produced this run, every field resolved; save it as a "
            "<code>.toml</code> file to run it again with <code>phuav run FILE.toml</code>.</p>",
            f'<pre class="toml">{e(to_toml(scenario))}</pre>',
        ]
    parts += [
        '<h2 id="columns">Columns of log.csv</h2>',
        f"<p>{n_rows} rows, one per logged sample"
        + (f", t = {t_span[0]:g} … {t_span[1]:g} s" if t_span else "")
        + "; k numbers the rotors.</p>",
        _table(_column_rows(columns)),
        f"<footer>Written by phuav {e(__version__)} from {e(str(d))}.</footer>",
        "</body>",
        "</html>",
        "",
    ]
    return "\n".join(p for p in parts if p)


def _paper_block(p) -> str:
    """What the paper reports beside the run's values (metadata.json ``paper``,
    from the scenario's ``[[paper.compare]]``: :mod:`phuav.app.paper`)."""
    if not p:
        return ""
    e = html.escape
    rows = "".join(
        f"<tr><th>{e(r['quantity'])}</th><td>{e(r['paper'])}</td><td>{e(r['simulation'])}</td></tr>"
        for r in p.get("compare") or []
    )
    table = (
        '<table class="paper"><tr><th>quantity</th><th>paper</th><th>this run</th></tr>'
        f"{rows}</table>"
        if rows
        else ""
    )
    notes = f"<p>{e(p['notes'])}</p>" if p.get("notes") else ""
    return f'<h2 id="paper">Paper versus simulation</h2>{table}{notes}'


def _warnings_block(warnings) -> str:
    """The run's warnings (metadata.json ``warnings``), as the CLI printed them."""
    if not warnings:
        return ""
    items = "".join(f"<li>{html.escape(str(w))}</li>" for w in warnings)
    return f'<h2>Warnings</h2><ul class="warnings">{items}</ul>'


def _provenance_block(p) -> str:
    """Where the run came from (metadata.json ``provenance``)."""
    if not p:
        return ""
    commit = p.get("git_commit")
    rows = [
        ("created (UTC)", str(p.get("created", ""))),
        ("command", " ".join(str(a) for a in p.get("command") or [])),
        ("git commit", (commit + (" (dirty)" if p.get("git_dirty") else "")) if commit
         else "not run from a git checkout"),
        ("python / numpy / numba", f"{p.get('python')} / {p.get('numpy')} / {p.get('numba')}"),
        ("platform", str(p.get("platform", ""))),
        ("cpu (numba's target)", "{model} ({numba_target}: {simd})".format(**p["cpu"])
         if p.get("cpu") else "not recorded"),
        ("numba cache", str((p.get("numba_cache") or {}).get("dir", ""))),
    ]  # fmt: skip
    return "<h2>Provenance</h2>" + _table(rows)


def _table(rows) -> str:
    body = "".join(
        f'<tr><th>{html.escape(k)}</th><td class="num">{html.escape(v)}</td></tr>' for k, v in rows
    )
    return f"<table>{body}</table>"


def _figure(path: Path, mime: str, data: bytes) -> str:
    if len(data) > MAX_EMBED_BYTES:
        return (
            f"<p>{html.escape(path.name)} ({len(data) / 2**20:.1f} MB) is in the run's folder; "
            f"it is larger than {MAX_EMBED_BYTES // 2**20} MB and not embedded here.</p>"
        )
    b64 = base64.b64encode(data).decode("ascii")
    caption = _FIGURE_CAPTIONS.get(path.stem, "")
    cap = html.escape(path.name + (": " + caption if caption else ""))
    return (
        f'<figure id="fig-{html.escape(path.stem)}"><img src="data:{mime};base64,{b64}" '
        f'alt="{html.escape(path.stem)}"><figcaption>{cap}</figcaption></figure>'
    )


def _images(d: Path):
    files = [p for p in d.iterdir() if p.is_file() and p.suffix.lower() in _MIME]
    rank = {n: i for i, n in enumerate(_FIGURE_ORDER)}
    files.sort(key=lambda p: (rank.get(p.stem, len(rank)), p.name))
    return [(p, _MIME[p.suffix.lower()], p.read_bytes()) for p in files]


def _read_log(path: Path):
    """Column names, number of rows and (first, last) time of ``log.csv``."""
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        columns = next(reader, [])
        first = last = None
        n = 0
        for row in reader:
            if not row:
                continue
            if first is None:
                first = row
            last = row
            n += 1
    t_span = None
    if first is not None and columns and columns[0] == "t":
        try:
            t_span = (float(first[0]), float(last[0]))
        except ValueError:
            t_span = None
    return columns, n, t_span


# ------------------------------------------------------------------ rows
def _summary_rows(summary: dict):
    rows = []
    for key, value in summary.items():
        if key == "reason":
            continue
        label, unit = _SUMMARY_LABELS.get(key) or _label(key)
        if key.startswith("settling_time") and isinstance(value, float) and math.isnan(value):
            text = "not settled"
        elif isinstance(value, list):
            text = ", ".join(f"{k + 1}: {_num(v)}" for k, v in enumerate(value))
            text += f" {unit}" if unit else ""
        else:
            text = _num(value) + (f" {unit}" if unit else "")
        rows.append((label, text))
    return rows


def _run_rows(meta, d, n_rows, t_span, version, current):
    sc = meta.get("scenario") or {}
    rows = [("folder", str(d)), ("scenario", str(meta.get("scenario_name") or sc.get("name", "")))]
    if "vehicle" in meta:
        rows.append(("vehicle", f"{meta['vehicle']} ({meta.get('n_rotors', '?')} rotors)"))
    for key, label, unit in (("duration", "duration", "s"), ("seed", "seed", "")):
        value = meta.get(key, sc.get(key))
        if value is not None:
            rows.append((label, _num(value) + (f" {unit}" if unit else "")))
    ideal = meta.get("ideal", sc.get("ideal"))
    if ideal is not None:
        rows.append(("actuation", "ideal" if ideal else "realistic (motor lag, thrust limits)"))
    if "status" in meta:
        rows.append(("status", str(meta["status"])))
    span = f", t = {t_span[0]:g} … {t_span[1]:g} s" if t_span else ""
    rows.append(("log", f"{n_rows} rows{span}"))
    rows.append(("phuav version", str(version)))
    if str(version) != current:
        rows.append(("report written by", f"phuav {current}"))
    return rows


def _column_rows(columns):
    """Group the columns by meaning: one row per pattern, naming the columns present."""
    groups: dict[str, list[str]] = {}
    order = []
    from phuav.sim.results import describe_column  # the columns' one declaration

    for col in columns:
        d = describe_column(col)
        meaning = (
            "(no description available)"
            if d is None
            else (d[0] + (f" [{d[1]}]" if d[1] and d[1] != "flag" else ""))
        )
        if meaning not in groups:
            groups[meaning] = []
            order.append(meaning)
        groups[meaning].append(col)
    rows = []
    for meaning in order:
        cols = groups[meaning]
        name = ", ".join(cols) if len(cols) <= 3 else f"{cols[0]} … {cols[-1]}"
        rows.append((name, meaning))
    return rows


def _label(key: str):
    """``max_force_normal_N`` -> ("max force normal", "N")."""
    head, _, tail = key.rpartition("_")
    if head and tail in _UNITS:
        return head.replace("_", " "), _UNITS[tail]
    return key.replace("_", " "), ""


def _num(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.4g}" if (v == 0 or 1e-3 <= abs(v) < 1e5) else f"{v:.3e}"
    return str(v)


# ------------------------------------------------------------------ TOML
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def to_toml(data: dict) -> str:
    """A JSON-like mapping as TOML text (what ``tomllib.loads`` reads back).

    Mappings become ``[tables]`` (their plain keys first), lists become
    arrays, lists of mappings arrays of inline tables, one per line.  TOML has
    no null: a ``None`` field is written as a comment (``# wind: not set``) in
    a table and left out of an inline table or an array.

    Parameters
    ----------
    data : dict
        Keys are strings; values are dicts, lists, strings, numbers, booleans
        or None.

    Returns
    -------
    str
        The TOML document.
    """
    lines: list[str] = []
    _toml_table(data, [], lines)
    return "\n".join(lines).strip("\n") + "\n"


def _toml_table(table: dict, path: list, lines: list):
    plain = [(k, v) for k, v in table.items() if not isinstance(v, dict)]
    subtables = [(k, v) for k, v in table.items() if isinstance(v, dict)]
    if path and (plain or not subtables):
        if lines:
            lines.append("")
        lines.append("[" + ".".join(_toml_key(k) for k in path) + "]")
    for key, value in plain:
        if value is None:
            lines.append(f"# {key}: not set")
        elif isinstance(value, list) and any(isinstance(x, dict) for x in value):
            lines.append(f"{_toml_key(key)} = [")
            lines.extend(f"  {_toml_value(x)}," for x in value)
            lines.append("]")
        else:
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
    for key, value in subtables:
        _toml_table(value, [*path, key], lines)


def _toml_key(key) -> str:
    key = str(key)
    return key if _BARE_KEY.fullmatch(key) else _toml_string(key)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v if x is not None) + "]"
    if isinstance(v, dict):
        items = [f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items() if x is not None]
        return "{ " + ", ".join(items) + " }" if items else "{}"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as TOML")


_ESCAPES = {
    '"': '\\"',
    "\\": "\\\\",
    "\b": "\\b",
    "\t": "\\t",
    "\n": "\\n",
    "\f": "\\f",
    "\r": "\\r",
}


def _toml_string(s: str) -> str:
    out = []
    for ch in s:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'
