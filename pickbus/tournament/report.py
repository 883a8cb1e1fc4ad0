"""The tournament's ``index.html``.

Input: the ranked standings rows (:mod:`.standings`), the match results (:mod:`.play`'s dicts) and
a few facts about the run. Output: one self-contained HTML page (inline CSS, inline SVG, no
scripts, no external resource: it opens from the file system with no server and no network): the
standings table (``<table id="standings">``, a row per entry), then per match its result, the
score of both sides over time as an SVG step plot (from the referee's scores and events), a strip
of overview frames (inline JPEG ``data:`` images, :mod:`.strip`), the forfeit reasons, the
referee's events and each side's log tail.
"""

from __future__ import annotations

import html
from typing import Any, Mapping, Sequence

from pickbus.tournament.standings import Row, decide

__all__ = ["render", "score_plot"]

_COLOURS = {"red": "#c62828", "blue": "#1565c0"}
_CSS = """
body{font-family:system-ui,sans-serif;margin:2em;max-width:70em;color:#222}
table{border-collapse:collapse;margin:1em 0}th,td{border:1px solid #ccc;padding:.3em .6em;text-align:right}
th{background:#f3f3f3}td.l,th.l{text-align:left}section{border-top:1px solid #ddd;margin-top:1.5em;padding-top:.5em}
.forfeit{color:#b71c1c;font-weight:600}.red{color:#c62828}.blue{color:#1565c0}.void{color:#6d4c41}
pre{background:#f7f7f7;padding:.5em;overflow-x:auto;font-size:.8em;max-height:24em}
.strip{display:flex;gap:.3em;overflow-x:auto;margin:.5em 0}.strip figure{margin:0;text-align:center}
.strip img{width:160px;display:block;border:1px solid #ccc}.strip figcaption{font-size:.75em;color:#666}
.sides{display:flex;gap:2em;flex-wrap:wrap}.sides>div{flex:1;min-width:20em}small{color:#666}
"""


def _e(x: object) -> str:
    return html.escape(str(x), quote=True)


def score_plot(samples: Sequence[Sequence[float]], duration: float, events: Sequence[Mapping[str, Any]] = (),
               width: int = 560, height: int = 180) -> str:
    """An inline SVG: each side's score (``samples``: [match s, red, blue]) as a step line over
    ``[0, duration]`` match s, the referee's stacked / toppled events as ticks on the time axis."""
    pad_l, pad_b, pad_t, pad_r = 44, 24, 10, 10
    w, h = width - pad_l - pad_r, height - pad_t - pad_b
    t_max = max([duration] + [float(s[0]) for s in samples]) or 1.0
    y_max = max([1.0] + [float(v) for s in samples for v in s[1:3]]) * 1.1

    def x(t: float) -> float:
        return pad_l + w * min(max(t, 0.0), t_max) / t_max

    def y(v: float) -> float:
        return pad_t + h - h * v / y_max

    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
             f'viewBox="0 0 {width} {height}" role="img" aria-label="score over time">',
             f'<rect x="{pad_l}" y="{pad_t}" width="{w}" height="{h}" fill="#fafafa" stroke="#bbb"/>']
    top = y_max / 1.1
    for frac in (0.0, 0.5, 1.0):
        v = top * frac
        label = f"{v:.0f}" if top >= 10 else f"{v:.1f}"
        parts.append(f'<text x="{pad_l - 4}" y="{y(v) + 4:.1f}" font-size="10" text-anchor="end">{label}</text>')
    for frac in (0.0, 0.25, 0.5, 0.75, 1.0):
        t = t_max * frac
        parts.append(f'<text x="{x(t):.1f}" y="{height - 8}" font-size="10" text-anchor="middle">{t:.0f} s</text>')
    for ev in events:
        if ev.get("kind") in ("stacked", "toppled", "removed"):
            c = _COLOURS.get(str(ev.get("team")), "#555")
            xe = x(float(ev.get("t") or 0.0))
            dash = ' stroke-dasharray="2,2"' if ev.get("kind") != "stacked" else ""
            parts.append(f'<line x1="{xe:.1f}" y1="{pad_t + h}" x2="{xe:.1f}" y2="{pad_t + h - 8}" '
                         f'stroke="{c}"{dash}><title>{_e(ev.get("team"))} {_e(ev.get("kind"))} '
                         f'{_e(ev.get("block"))} at {float(ev.get("t") or 0):.1f} s</title></line>')
    for i, team in enumerate(("red", "blue")):
        pts: list[str] = [f"{x(0):.1f},{y(0):.1f}"]
        prev = 0.0
        for s in samples:
            t, v = float(s[0]), float(s[1 + i])
            pts += [f"{x(t):.1f},{y(prev):.1f}", f"{x(t):.1f},{y(v):.1f}"]
            prev = v
        pts.append(f"{x(t_max):.1f},{y(prev):.1f}")
        parts.append(f'<polyline fill="none" stroke="{_COLOURS[team]}" stroke-width="2" points="{" ".join(pts)}">'
                     f'<title>{team}</title></polyline>')
    parts.append("</svg>")
    return "".join(parts)


def _standings_table(rows: Sequence[Row]) -> str:
    head = ("<tr><th>rank</th><th class=l>entry</th><th>played</th><th>W</th><th>D</th><th>L</th><th>points</th>"
            "<th>total score</th><th>blocks stacked</th><th>forfeits</th></tr>")
    body = "".join(f"<tr><td>{r.rank}</td><td class=l>{_e(r.entry)}</td><td>{r.played}</td><td>{r.wins}</td>"
                   f"<td>{r.draws}</td><td>{r.losses}</td><td>{r.points}</td><td>{r.score:.1f}</td>"
                   f"<td>{r.stacked}</td><td>{r.forfeits}</td></tr>" for r in rows)
    return f'<table id="standings"><thead>{head}</thead><tbody>{body}</tbody></table>'


def _side(team: str, s: Mapping[str, Any]) -> str:
    ex = s.get("exit") or {}
    out = [f'<div><h4 class="{team}">{team}: {_e(s["entry"])} <small>{_e(s.get("describe", ""))}</small></h4>',
           f'<p>score {float(s.get("score") or 0):.1f}, stacked {s.get("static_stacked", 0)} static + '
           f'{s.get("dynamic_stacked", 0)} dynamic, toppled {s.get("toppled", 0)}; exit: '
           f'{_e(ex.get("describe") or "running at the end")}'
           + (f' at t={float(ex["at_s"]):.1f} s' if ex.get("at_s") is not None else "")
           + (f'; CPU {s["cpu_s"]} s' if s.get("cpu_s") is not None else "")
           + (f'; held the lockstep clock {s["clock_held_s"]} wall s' if s.get("clock_held_s") else "") + "</p>"]
    if s.get("forfeit"):
        out.append(f'<p class="forfeit">forfeit: {_e(s["forfeit"])}</p>')
    for err in s.get("errors") or []:
        out.append(f"<p><small>error: {_e(err)}</small></p>")
    tail = "\n".join(s.get("log_tail") or []) or "(empty)"
    out.append(f"<details><summary>log tail</summary><pre>{_e(tail)}</pre></details></div>")
    return "".join(out)


def _strip(frames: Sequence[Sequence[Any]]) -> str:
    """The overview frames ([match s, JPEG base64]) as a row of inline images with their times."""
    cells = "".join(f'<figure><img alt="overview at {float(t):.0f} s" src="data:image/jpeg;base64,{_e(b64)}">'
                    f"<figcaption>{float(t):.0f} s</figcaption></figure>"
                    for t, b64 in frames if isinstance(b64, str) and b64.isascii())
    return f'<div class="strip">{cells}</div>' if cells else ""


def _match(r: Mapping[str, Any]) -> str:
    red, blue = r["red"], r["blue"]
    verdict = decide(float(red.get("score") or 0), float(blue.get("score") or 0), red.get("forfeit"),
                     blue.get("forfeit"))
    head = (f'<section id="{_e(r["id"])}"><h3>{_e(r["id"])}: <span class=red>{_e(red["entry"])}</span> '
            f'{float(red.get("score") or 0):.1f} : {float(blue.get("score") or 0):.1f} '
            f'<span class=blue>{_e(blue["entry"])}</span></h3>'
            f'<p>seed {r["seed"]}' + (f', round {r["round"]}' if r.get("round") else "")
            + f'; red {verdict["red"]}, blue {verdict["blue"]}; ended: {_e(r.get("end", ""))}; '
            + (f'sim {r["sim_time_s"]} s' if r.get("sim_time_s") is not None else "no final score")
            + f' in {r.get("wall_s")} wall s</p>')
    if r.get("void"):
        head += f'<p class="void">void (does not count): {_e(r["void"])}</p>'
    strip = _strip(r.get("overview") or [])
    plot = score_plot(r.get("scores_over_time") or [], float(r.get("duration_s") or 0), r.get("events") or [])
    evs = r.get("events") or []
    ev_text = "; ".join(f'{float(e.get("t") or 0):.1f} s {e.get("team") or "-"} {e.get("kind")} {e.get("block") or ""}'
                        for e in evs) or "none"
    return (head + plot + strip + f"<p><small>referee's events: {_e(ev_text)}</small></p>"
            + f'<div class="sides">{_side("red", red)}{_side("blue", blue)}</div></section>')


def render(rows: Sequence[Row], results: Sequence[Mapping[str, Any]], meta: Mapping[str, Any]) -> str:
    """The page (see the module doc)."""
    info = ", ".join(f"{_e(k)}: {_e(v)}" for k, v in meta.items())
    forfeits = [(r["id"], side, r[side]["entry"], r[side]["forfeit"]) for r in results for side in ("red", "blue")
                if r[side].get("forfeit")]
    ff = "".join(f'<li><a href="#{_e(i)}">{_e(i)}</a>: {_e(name)} ({side}): {_e(why)}</li>'
                 for i, side, name, why in forfeits) or "<li>none</li>"
    matches = "".join(_match(r) for r in results)
    return ("<!DOCTYPE html><html lang=en><head><meta charset=utf-8><link rel=icon href='data:,'>"
            "<title>pickbus tournament</title>"
            f"<style>{_CSS}</style></head><body><h1>pickbus tournament</h1><p><small>{info}</small></p>"
            f"<h2>Standings</h2>{_standings_table(rows)}<h2>Forfeits</h2><ul>{ff}</ul>"
            f"<h2>Matches</h2>{matches}</body></html>\n")
