"""HTML templates (Jinja2) of the study report and the report index; one stylesheet for screen and print.

The same HTML is the page (``index.html``) and the source of the PDF (WeasyPrint): the
``@page`` rules give A4 pages with the study title and page numbers.
"""

from __future__ import annotations

CSS = """
body{font-family:"DejaVu Sans",Helvetica,Arial,sans-serif;max-width:62em;margin:1.5em auto;padding:0 1em;
 line-height:1.4;color:#111;font-size:11pt}
h1{font-size:1.6em;margin-bottom:.2em}h2{border-bottom:1px solid #999;margin-top:1.6em;font-size:1.3em}
h3{font-size:1.05em;margin-bottom:.3em}
table{border-collapse:collapse;font-size:.8em;margin:.6em 0}td,th{border:1px solid #bbb;padding:2px 5px;
 vertical-align:top}th{background:#eee;text-align:left}td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
thead{display:table-header-group}tr{break-inside:avoid}
figure{margin:1em 0;break-inside:avoid}figure svg{width:100%;height:auto;max-width:42em;display:block}
figcaption{font-size:.85em;color:#333}table.rig{font-size:.72em}.meta{color:#444;font-size:.9em}.summary{font-size:1.05em}
.warning{color:#8a3b00}.fail{color:#a00000;font-weight:bold}.ok{color:#106010}.assume{color:#8a5000}
pre{font-size:.72em;white-space:pre-wrap;background:#f4f4f4;padding:.5em;overflow-wrap:anywhere}
code{font-size:.92em}a{color:#0645ad}
@page{size:A4;margin:16mm 13mm 17mm 13mm;
 @top-left{content:string(title);font-size:8pt;color:#555;font-family:"DejaVu Sans",Helvetica,Arial,sans-serif}
 @bottom-right{content:"page " counter(page) " of " counter(pages);font-size:8pt;color:#555;
  font-family:"DejaVu Sans",Helvetica,Arial,sans-serif}}
@media print{body{max-width:none;margin:0;padding:0;font-size:9.5pt}h1{string-set:title content()}
 h2{break-after:avoid}h3{break-after:avoid}figure svg{max-width:100%}}
"""

STUDY = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{{ title }}</title>
<meta name="generator" content="fsms-design {{ prov.version }}">
<style>{{ css|safe }}</style></head><body>
<h1 id="top">{{ title }}</h1>
<p class="meta">Study <code>{{ name }}</code> (kind <code>{{ kind }}</code>{% if quick %}, quick size{% endif %});
status <span class="{{ 'ok' if status == 'ok' else 'fail' }}">{{ status }}</span>; run {{ prov.date }};
{% if has_pdf %}<a href="report.pdf">PDF version</a>; {% endif %}<a href="data.json">data (JSON)</a>.</p>

<h2 id="summary">Summary</h2>
{% if error %}<p class="fail" id="study-error">Study failed: {{ error }}</p><pre>{{ traceback }}</pre>{% endif %}
{% if summary %}<p class="summary" id="result"><b>Result:</b>
<span id="summary-text">{{ summary }}</span></p>{% endif %}
{% if failed %}<p class="fail">{{ failed|length }} of {{ cases|length }} case(s) failed and are missing from the
 results below: see <a href="#cases">Cases</a>.</p>{% endif %}
{% if findings %}<ul>{% for f in findings %}<li>
{%- if f.status %}<span class="status status-{{ f.status }}">{{ f.status }}</span> {% endif %}{{ f.text }}
{%- if f.reason %} <em>({{ f.reason }})</em>{% endif %}</li>{% endfor %}</ul>{% endif %}
{% if description %}<p>{{ description }}</p>{% endif %}

{% if figures %}<h2 id="figures">Figures</h2>
{% for f in figures %}<figure id="fig-{{ f.name }}">{{ f.svg|safe }}
<figcaption><b>Figure {{ loop.index }}.</b> {{ f.caption }} (<a href="{{ f.name }}.svg">SVG</a>,
<a href="{{ f.name }}.png">PNG</a>)</figcaption></figure>
{% endfor %}{% endif %}

{% if tables %}<h2 id="tables">Tables</h2>
{% for t in tables %}<h3 id="table-{{ t.name }}-title">Table {{ loop.index }}. {{ t.title }}</h3>
<table id="table-{{ t.name }}"><thead><tr>{% for h in t.headers %}<th>{{ h }}</th>{% endfor %}</tr></thead><tbody>
{% for row in t.rows %}<tr>{% for v in row %}<td{% if v is number %} class="num"{% endif %}>{{ fmt(v) }}</td>
{%- endfor %}</tr>
{% endfor %}</tbody></table>
<p class="meta">{% if t.note %}{{ t.note }} {% endif %}Data: <a href="{{ t.name }}.csv">{{ t.name }}.csv</a>.</p>
{% endfor %}{% endif %}

<h2 id="cases">Cases</h2>
<p>{{ cases|length }} case(s): {{ cases|length - failed|length }} succeeded ({{ n_cached }} from the cache),
{{ failed|length }} failed. Cases ran in {{ executor }}. Each case's generator is seeded with the first 63 bits of
sha256("{{ seed }}:&lt;case key&gt;") (study seed {{ seed }}). Every case with its seed, status and run time:
<a href="cases.csv">cases.csv</a>.</p>
{% if failed %}<table id="failed-cases"><thead><tr><th>case</th><th>error</th></tr></thead><tbody>
{% for c in failed %}<tr><td>{{ c.key }}</td><td class="fail">{{ c.error }}</td></tr>{% endfor %}</tbody></table>
{% for c in failed %}<h3 id="trace-{{ loop.index }}">Traceback of {{ c.key }}</h3>
<pre>{{ c.traceback }}</pre>{% endfor %}
{% endif %}

<h2 id="audit">Parameter audit</h2>
{% for r in rigs %}<h3 id="audit-{{ loop.index }}">{{ r.label }}</h3>
<ul>{% for f in r.audit %}<li class="{{ f.level }}"><b>{{ f.level }}</b> <code>{{ f.key }}</code>: {{ f.message }}</li>
{% endfor %}</ul>{% endfor %}

<h2 id="rigs">Rig parameters</h2>
<p>Values in SI units, one column per rig ({% for r in rigs %}<b>{{ r.label }}</b>: {{ r.source }}
{{- '; ' if not loop.last }}{% endfor %}); the last column says which values are assumptions (not given by
the paper) and why.</p>
<table class="rig" id="rig-parameters"><thead><tr><th>key</th><th>unit</th>{% for r in rigs %}<th>{{ r.label }}</th>
{%- endfor %}<th>description</th><th>assumption</th></tr></thead>
<tbody>{% for row in rig_rows %}<tr><td><code>{{ row.key }}</code></td><td>{{ row.unit }}</td>
{%- for v in row.cells %}<td class="num">{{ fmt(v) }}</td>{% endfor %}<td>{{ row.description }}</td>
<td class="assume">{{ row.assumption }}</td></tr>
{% endfor %}</tbody></table>

<h2 id="provenance">Provenance</h2>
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
Each study has a self-contained page, a PDF and its data (CSV, JSON).</p>
<table id="studies"><thead><tr><th>study</th><th>status</th><th>result</th><th>PDF</th><th>run time [s]</th>
<th>date (UTC)</th></tr></thead><tbody>
{% for e in entries %}<tr id="study-{{ e.name }}"><td><a href="{{ e.name }}/index.html">{{ e.title }}</a><br>
<code>{{ e.name }}</code>{% if e.quick %} (quick){% endif %}</td>
<td class="{{ 'ok' if e.status == 'ok' else 'fail' }}">{{ e.status_text }}</td>
<td class="summary">{{ e.summary }}</td>
<td>{% if e.pdf %}<a href="{{ e.name }}/report.pdf">PDF</a>{% else %}–{% endif %}</td>
<td class="num">{{ '%.2f'|format(e.wall_s) }}</td><td>{{ e.date }}</td></tr>
{% endfor %}</tbody></table>
</body></html>
"""
