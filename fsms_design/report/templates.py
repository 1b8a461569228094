"""HTML templates (Jinja2) of the study report and the report index; one stylesheet for screen and print.

The same HTML is the page (``index.html``) and the source of the PDF (WeasyPrint): the
``@page`` rules give A4 pages with the study title and page numbers.
"""

from __future__ import annotations

#: A4 [mm] (width, height) of a portrait page.
A4_MM = (210.0, 297.0)
#: The ``@page`` margins [mm] (top, right, bottom, left) of portrait and landscape pages: the CSS below, the
#: table widths the writer sizes tables for and the rendered-page check (:mod:`.pages`) all use these.
PAGE_MARGINS_MM = {"portrait": (16.0, 13.0, 17.0, 13.0), "landscape": (13.0, 13.0, 14.0, 13.0)}
#: Font size [pt] of the running header (title, top left) and footer (page number, bottom right).
MARGIN_TEXT_PT = 8.0


def _margin_css(kind: str) -> str:
    return " ".join(f"{v:g}mm" for v in PAGE_MARGINS_MM[kind])


_PAGE_CSS = (
    f"@page{{size:A4;margin:{_margin_css('portrait')};\n"
    f" @top-left{{content:string(title);font-size:{MARGIN_TEXT_PT:g}pt;color:#555;"
    'font-family:"DejaVu Sans",Helvetica,Arial,sans-serif}\n'
    f' @bottom-right{{content:"page " counter(page) " of " counter(pages);font-size:{MARGIN_TEXT_PT:g}pt;color:#555;\n'
    '  font-family:"DejaVu Sans",Helvetica,Arial,sans-serif}}\n'
    f"@page landscape{{size:A4 landscape;margin:{_margin_css('landscape')}}}\n")

CSS = """
body{font-family:"DejaVu Sans",Helvetica,Arial,sans-serif;max-width:62em;margin:1.5em auto;padding:0 1em;
 line-height:1.4;color:#111;font-size:11pt}
h1{font-size:1.6em;margin-bottom:.2em}h2{border-bottom:1px solid #999;margin-top:1.6em;font-size:1.3em}
h3{font-size:1.05em;margin-bottom:.3em}
h1{bookmark-level:1}h2{bookmark-level:2}h3{bookmark-level:3}h4,h5,h6{bookmark-level:none}
table{border-collapse:collapse;font-size:.8em;margin:.6em 0;max-width:100%}td,th{border:1px solid #bbb;
 padding:2px 4px;vertical-align:top;overflow-wrap:break-word}th{background:#eee;text-align:left;font-weight:600}
td.num{text-align:right;font-variant-numeric:tabular-nums}
thead{display:table-header-group}tr{break-inside:avoid}
table.wide{font-size:.7em}table.wide td,table.wide th{padding:1px 3px}
figure{margin:1em 0;break-inside:avoid;page-break-inside:avoid}
figure svg{width:100%;height:auto;max-width:42em;max-height:20cm;display:block}
figcaption{font-size:.85em;color:#333;break-before:avoid}table.rig{font-size:.72em}.meta{color:#444;font-size:.9em}
.summary{font-size:1.05em}
.warning{color:#8a3b00}.fail{color:#a00000;font-weight:bold}.ok{color:#106010}.assume{color:#8a5000}
.status{display:inline-block;padding:0 .35em;border-radius:.25em;font-size:.85em;font-weight:bold;color:#fff;
 background:#666;white-space:nowrap}
.status-ok{background:#17701f}.status-warning,.status-no-decay,.status-fit-poor{background:#a85f00}
.status-target-missed,.status-saturated{background:#b33c00}
.status-spillover-unstable,.status-unstable,.status-singular_M_rf,.status-diverged,.status-failed{background:#a00000}
.exec{border:1px solid #999;background:#f7f7f7;padding:.4em .8em;margin:.6em 0;break-inside:avoid}
.exec dt{font-weight:bold;margin-top:.3em}.exec dd{margin-left:1.2em}
nav.toc ol{margin:.2em 0;padding-left:2.2em}nav.toc{font-size:.9em}
tr.override td{background:#fff4d6}
pre{font-size:.72em;white-space:pre-wrap;background:#f4f4f4;padding:.5em;overflow-wrap:anywhere}
code{font-size:.92em;overflow-wrap:anywhere}td code,th code{overflow-wrap:break-word}a{color:#0645ad}
@PAGE@@media print{body{max-width:none;margin:0;padding:0;font-size:9.5pt}h1{string-set:title content()}
 h2{break-after:avoid}h3{break-after:avoid}figure svg{max-width:100%}
 section.landscape{page:landscape}
 nav.toc a::after{content:leader('.') target-counter(attr(href), page)}}
""".replace("@PAGE@", _PAGE_CSS)

STUDY = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{{ title }}</title>
<meta name="generator" content="fsms-design {{ prov.version }}">
<style>{{ css|safe }}</style></head><body>
<h1 id="top">{{ title }}</h1>
<p class="meta">Study <code>{{ name }}</code> (kind <code>{{ kind }}</code>{% if quick %}, quick size{% endif %});
verdict <span class="status status-{{ verdict.status }}" id="verdict-status">{{ verdict.status }}</span>;
run {{ prov.date }} in {{ fmt(prov.wall_s) }} s;
{% if has_pdf %}<a href="report.pdf">PDF version</a>; {% endif %}<a href="data.json">data (JSON)</a>.</p>

<h2 id="executive">Executive summary</h2>
<div class="exec"><dl>
<dt>Question</dt><dd id="exec-question">{{ executive.question }}</dd>
<dt>Answer</dt><dd id="exec-answer">{{ executive.answer }}</dd>
<dt>Verdict</dt><dd><span class="status status-{{ verdict.status }}">{{ verdict.status }}</span>
{% if verdict.reason %}<span id="verdict-reason">{{ verdict.reason }}</span>{% endif %}</dd>
<dt>Confidence</dt><dd id="exec-confidence">{{ executive.confidence }}</dd>
<dt>Caveats</dt><dd>{% if executive.caveats %}<ul id="exec-caveats">{% for c in executive.caveats %}<li>{{ c }}</li>
{% endfor %}</ul>{% else %}none found in the data{% endif %}</dd>
</dl></div>
{% if error %}<p class="fail" id="study-error">Study failed: {{ error }}</p><pre>{{ traceback }}</pre>{% endif %}
{% if summary %}<p class="summary" id="result"><b>Headline:</b>
<span id="summary-text">{{ summary }}</span></p>{% endif %}
{% if failed %}<p class="fail">{{ failed|length }} of {{ cases|length }} case(s) failed and are missing from the
 results below: see <a href="#cases">Appendix B</a>.</p>{% endif %}

<nav class="toc" id="contents"><b>Contents</b><ol>
{% for s in toc %}<li><a href="#{{ s.id }}">{{ s.title }}</a>{% if s.children %}<ol>
{% for c in s.children %}<li><a href="#{{ c.id }}">{{ c.title }}</a></li>{% endfor %}</ol>{% endif %}</li>
{% endfor %}</ol></nav>

{% if findings %}<h2 id="findings">Findings</h2>
<ul id="findings-list">{% for f in findings %}<li id="finding-{{ loop.index }}">
{%- if f.status %}<span class="status status-{{ f.status }}">{{ f.status }}</span> {% endif %}{{ f.text }}
{%- if f.reason %} <em>({{ f.reason }})</em>{% endif %}</li>{% endfor %}</ul>{% endif %}
{% if description %}<p>{{ description }}</p>{% endif %}

{% if figures %}<h2 id="figures">Figures</h2>
{% for f in figures %}<figure id="fig-{{ f.name }}">{{ f.svg|safe }}
<figcaption><b>Figure {{ loop.index }}.</b> {{ f.caption }} (<a href="{{ f.name }}.svg">SVG</a>,
<a href="{{ f.name }}.png">PNG</a>)</figcaption></figure>
{% endfor %}{% endif %}

{% if tables %}<h2 id="tables">Tables</h2>
{% for t in tables %}<section class="{{ 'landscape' if t.landscape else 'portrait' }}">
<h3 id="table-{{ t.name }}-title">Table {{ loop.index }}. {{ t.title }}</h3>
<table id="table-{{ t.name }}" class="{{ 'wide' if t.wide else '' }}"><thead><tr>
{%- for h in t.headers %}<th>{{ h }}</th>{%- endfor %}</tr></thead><tbody>
{% for row in t.rows %}<tr>{% for v in row %}<td{% if v is number %} class="num"{% endif %}>{{ fmt(v) }}</td>
{%- endfor %}</tr>
{% endfor %}</tbody></table>
<p class="meta">{% if t.note %}{{ t.note }} {% endif %}Numbers to {{ sig }} significant figures; full precision in
<a href="{{ t.name }}.csv">{{ t.name }}.csv</a>.</p></section>
{% endfor %}{% endif %}

<h2 id="conclusion">Conclusion and caveats</h2>
<p id="conclusion-text">Verdict <span class="status status-{{ verdict.status }}">{{ verdict.status }}</span>
{%- if verdict.reason %} ({{ verdict.reason }}){% endif %}. {{ executive.answer }}</p>
{% set claims = findings|selectattr("status")|list %}{% if claims %}<p>Claims checked: {{ claims|length }},
of which {{ claims|selectattr("status", "equalto", "ok")|list|length }} hold (<code>ok</code>).</p>{% endif %}
<p><b>Caveats.</b></p>{% if executive.caveats %}<ul id="conclusion-caveats">{% for c in executive.caveats %}
<li>{{ c }}</li>{% endfor %}</ul>{% else %}<p>None found in the data.</p>{% endif %}

<h2 id="in-force">Appendix A. Values in force</h2>
<p>What this study sets or uses in place of its rigs' files (highlighted, listed first), then the study's own
parameters{% if quick %} (those the <code>[quick]</code> table changed are marked "quick"){% endif %}.</p>
<table id="overrides"><thead><tr><th>rig</th><th>key</th><th>value in force</th><th>unit</th><th>why</th></tr></thead>
<tbody>{% for o in overrides %}<tr class="override"><td>{{ o.rig or 'all' }}</td><td><code>{{ o.key }}</code></td>
<td class="num">{{ fmt(o.value) }}</td><td>{{ o.unit }}</td><td>{{ o.reason }}</td></tr>
{% endfor %}{% if not overrides %}<tr><td colspan="5">none: every rig value is used as its file gives it</td></tr>
{% endif %}</tbody></table>
<table id="study-parameters"><thead><tr><th>study parameter</th><th>value</th><th>set by</th></tr></thead><tbody>
{% for p in params %}<tr{% if p.quick %} class="override"{% endif %}><td><code>{{ p.key }}</code></td>
<td>{{ fmt(p.value) }}</td><td>{{ 'quick' if p.quick else p.source }}</td></tr>
{% endfor %}</tbody></table>

<h2 id="cases">Appendix B. Cases</h2>
<p>{{ cases|length }} case(s): {{ cases|length - failed|length }} succeeded ({{ n_cached }} from the cache),
{{ failed|length }} failed. Cases ran in {{ executor }}. Each case's generator is seeded with the first 63 bits of
sha256("{{ seed }}:&lt;case key&gt;") (study seed {{ seed }}). Every case with its seed, status and run time:
<a href="cases.csv">cases.csv</a>.</p>
{% if failed %}<table id="failed-cases"><thead><tr><th>case</th><th>error</th></tr></thead><tbody>
{% for c in failed %}<tr><td>{{ c.key }}</td><td class="fail">{{ c.error }}</td></tr>{% endfor %}</tbody></table>
{% for c in failed %}<h3 id="trace-{{ loop.index }}">Traceback of {{ c.key }}</h3>
<pre>{{ c.traceback }}</pre>{% endfor %}
{% endif %}

<h2 id="audit">Appendix C. Parameter audit</h2>
{% for r in rigs %}<h3 id="audit-{{ loop.index }}">{{ r.label }}</h3>
<ul>{% for f in r.audit %}<li class="{{ f.level }}"><b>{{ f.level }}</b> <code>{{ f.key }}</code>: {{ f.message }}</li>
{% endfor %}</ul>{% endfor %}

<h2 id="rigs">Appendix D. Rig parameters</h2>
<p>Values in SI units, one column per rig ({% for r in rigs %}<b>{{ r.label }}</b>: {{ r.source }}
{{- '; ' if not loop.last }}{% endfor %}), as the rig files give them; where the study uses another value it is
listed in <a href="#in-force">Appendix A</a> and marked here. The last column says which values are assumptions
(not given by the paper) and why.</p>
<table class="rig" id="rig-parameters"><thead><tr><th>key</th><th>unit</th>{% for r in rigs %}<th>{{ r.label }}</th>
{%- endfor %}<th>description</th><th>assumption</th></tr></thead>
<tbody>{% for row in rig_rows %}<tr{% if row.overridden %} class="override"{% endif %}><td><code>{{ row.key }}</code>
{%- if row.overridden %} <b>(see App. A)</b>{% endif %}</td><td>{{ row.unit }}</td>
{%- for v in row.cells %}<td class="num">{{ fmt(v) }}</td>{% endfor %}<td>{{ row.description }}</td>
<td class="assume">{{ row.assumption }}</td></tr>
{% endfor %}</tbody></table>

<h2 id="provenance">Appendix E. Provenance</h2>
<table id="provenance-table"><tbody>
<tr><th>date (UTC)</th><td>{{ prov.date }}</td></tr>
<tr><th>run time</th><td>{{ '%.2f'|format(prov.wall_s) }} s wall; {{ '%.2f'|format(prov.cases_s) }} s in cases
(sum, cached cases at their original cost)</td></tr>
<tr><th>fsms-design</th><td>{{ prov.version }} (code version {{ prov.code_version }})</td></tr>
<tr><th>git commit</th><td>{{ prov.git }}</td></tr>
<tr><th>study file</th><td><code>{{ prov.source }}</code>{% if quick %} with its [quick] overrides{% endif %}</td></tr>
<tr><th>study key</th><td><code>{{ prov.study_key }}</code></td></tr>
{% if prov.command %}<tr><th>command</th><td><code>{{ prov.command }}</code></td></tr>{% endif %}
<tr><th>Python</th><td>{{ prov.python }}</td></tr>
{% for k, v in prov.packages.items() %}<tr><th>{{ k }}</th><td>{{ v }}</td></tr>{% endfor %}
</tbody></table>
</body></html>
"""

INDEX = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>fsms-design reports</title>
<style>{{ css|safe }}</style></head><body>
<h1 id="top">fsms-design reports</h1>
<p class="meta">{{ entries|length }} stud{{ 'y' if entries|length == 1 else 'ies' }}; index written {{ date }}.
Each study has a self-contained page, a PDF and its data (CSV, JSON). The status is the worst of the study's
findings (<code>ok</code> only when every claim was achieved and measured).
{% if bench %}Benchmarks: <a href="bench/index.html" id="bench-link">the benchmark report</a>.{% endif %}</p>
<table id="studies"><thead><tr><th>study</th><th>status</th><th>why</th><th>headline</th><th>PDF</th>
<th>run time [s]</th><th>date (UTC)</th></tr></thead><tbody>
{% for e in entries %}<tr id="study-{{ e.name }}"><td><a href="{{ e.name }}/index.html">{{ e.title }}</a><br>
<code>{{ e.name }}</code>{% if e.quick %} (quick){% endif %}</td>
<td><span class="status status-{{ e.verdict }}">{{ e.verdict }}</span></td><td class="reason">{{ e.reason }}</td>
<td class="summary">{{ e.summary }}</td>
<td>{% if e.pdf %}<a href="{{ e.name }}/report.pdf">PDF</a>{% else %}–{% endif %}</td>
<td class="num">{{ '%.1f'|format(e.wall_s) }}</td><td>{{ e.date }}</td></tr>
{% endfor %}</tbody></table>
</body></html>
"""
