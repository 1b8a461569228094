"""The benchmark page (``reports/bench/index.html``): targets, then one section per benchmark."""

from __future__ import annotations

import json
from typing import Any

import jinja2

from ..report.templates import CSS
from ..report.writer import fmt

PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>fsms-design benchmarks</title>
<style>{{ css|safe }}</style></head><body>
<h1 id="top">fsms-design benchmarks{% if r.quick %} (quick size){% endif %}</h1>
<p class="meta">Run {{ r.date }} on {{ r.machine.cpus }} CPU(s), {{ r.machine.platform }},
Python {{ r.machine.python }}; git {{ r.git }}; {{ '%.1f'|format(r.wall_s) }} s in all.
<a href="results.json">data (JSON)</a>.</p>
<p class="summary" id="result"><b>{{ r.targets_met }} of {{ r.targets_total }} targets met.</b>
{% if r.quick %}Quick size: the problems are smaller than the targets' problems, so the numbers are
indicative only.{% endif %}</p>
<ul>{% for n in r.notes %}<li>{{ n }}</li>{% endfor %}</ul>

<h2 id="targets">Targets</h2>
<table id="targets-table"><thead><tr><th>target</th><th>goal</th><th>measured</th><th>met</th><th>note</th></tr>
</thead><tbody>{% for t in r.targets %}<tr><td>{{ t.name }}</td><td>{{ t.target }}</td>
<td class="num">{{ fmt(t.measured) }} {{ t.unit }}</td>
<td class="{{ 'ok' if t.met else 'fail' }}">{{ 'yes' if t.met else 'no' }}</td><td>{{ t.note }}</td></tr>
{% endfor %}</tbody></table>

{% for b in r.benchmarks %}<h2 id="bench-{{ b.name }}">{{ b.title or b.name }}</h2>
{% if b.error %}<p class="fail">Benchmark failed: {{ b.error }}</p><pre>{{ b.traceback }}</pre>{% else %}
<p class="meta">{{ '%.1f'|format(b.wall_s) }} s; load average before/after: {{ fmt(b.load_average.before) }} /
{{ fmt(b.load_average.after) }}; repetitions: {{ b.repetitions }}; order: {{ b.order|join(', ') }}.</p>
<h3>Problem</h3><table><tbody>
{% for k, v in b.problem.items() %}<tr><th>{{ k }}</th><td>{{ show(v) }}</td></tr>{% endfor %}
</tbody></table>
<h3>Accuracy</h3><p>{{ b.accuracy.check }}</p><pre>{{ pretty(b.accuracy) }}</pre>
{% set times = b.times_s or b.step_ms or (b.monte_carlo.times_s if b.monte_carlo else None) %}
{% if times %}<h3>Times{% if b.step_ms %} per step [ms]{% else %} [s]{% endif %}</h3>
<table><thead><tr><th>runner</th>{% for c in cols %}<th>{{ c }}</th>{% endfor %}
{% if b.step_ms %}<th>p99</th>{% endif %}<th>n</th></tr></thead><tbody>
{% for k, s in times.items() %}<tr><td>{{ k }}</td>
{% for c in cols %}<td class="num">{{ fmt(s[c]) }}</td>{% endfor %}
{% if b.step_ms %}<td class="num">{{ fmt(s.p99) }}</td>{% endif %}<td class="num">{{ s.n }}</td></tr>
{% endfor %}</tbody></table>{% endif %}
{% if b.ratios %}<h3>Paired ratios (slower / faster)</h3>
<table><thead><tr><th>pair</th>{% for c in cols %}<th>{{ c }}</th>{% endfor %}<th>n</th></tr></thead><tbody>
{% for k, s in b.ratios.items() %}<tr><td>{{ k }}</td>
{% for c in cols %}<td class="num">{{ fmt(s[c]) }}</td>{% endfor %}<td class="num">{{ s.n }}</td></tr>
{% endfor %}</tbody></table>{% endif %}
{% if b.sweep %}<h3>Damping-target sweep</h3><pre>{{ pretty(b.sweep) }}</pre>{% endif %}
{% if b.monte_carlo %}<h3>Monte Carlo</h3><pre>{{ pretty(b.monte_carlo) }}</pre>{% endif %}
{% if b.real_time_factor %}<p>Real-time factor: {{ fmt(b.real_time_factor.wall) }} (simulate() wall),
{{ fmt(b.real_time_factor.sample_loop_only) }} (sample loop only).</p>{% endif %}
{% endif %}{% endfor %}

<h2 id="provenance">Provenance</h2><table><tbody>
{% for k, v in r.packages.items() %}<tr><th>{{ k }}</th><td>{{ v }}</td></tr>{% endfor %}
<tr><th>threads</th><td>{{ show(r.machine.threads) }}</td></tr>
{% if r.command %}<tr><th>command</th><td><code>{{ r.command }}</code></td></tr>{% endif %}
</tbody></table>
</body></html>
"""


def _show(v: Any) -> str:
    if isinstance(v, dict):
        return "; ".join(f"{k}: {_show(x)}" for k, x in v.items())
    return fmt(v)


def _pretty(v: Any) -> str:
    return json.dumps(v, indent=1, default=str)


def render(report: dict[str, Any]) -> str:
    """The HTML page of a (finite) benchmark report."""
    env = jinja2.Environment(autoescape=True, undefined=jinja2.ChainableUndefined)
    return env.from_string(PAGE).render(r=report, css=CSS, fmt=fmt, show=_show, pretty=_pretty,
                                        cols=("median", "q1", "q3", "min", "max"))
