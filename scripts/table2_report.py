"""Writes scripts/table2.sh's results into docs/RESULTS.md (the paper's Table II
layout: rows task x method, columns demos per operation) and a bar chart into
docs/results/. Only the section of this task and scale is replaced, so the
tasks can be run one after another. Standard library only."""

import datetime
import json
import os
import platform
import re
import sys

task, scale, results_path, steps, episodes, eval_seed, path, model_sets = sys.argv[1:9]
model = ("the trainer's default model with " + model_sets.strip().replace("--set ", "")) if model_sets.strip() else "the trainer's default model"
out_dir = os.path.dirname(path) or "."
rows = [json.loads(line) for line in open(results_path) if line.strip()]
methods = [("smsl", "state-aware (SMSL)"), ("random-placement", "random placement")]

def demos_per_op(r):
    ops = len(r["eval"]["per_operation"]) or 1
    return round(r["build"]["demos"] / ops)

columns = sorted({r["seeds"] for r in rows})
cell = {(r["mode"], r["seeds"]): r for r in rows}
per_op = {n: demos_per_op(cell[("smsl", n)]) for n in columns if ("smsl", n) in cell}

cpu = "unknown CPU"
try:
    for line in open("/proc/cpuinfo"):
        if line.startswith("model name"):
            cpu = line.split(":", 1)[1].strip()
            break
except OSError:
    pass
# The commit the binaries were built from (table2.sh passes it; a dirty tree says so).
commit = os.environ.get("LEAP_TABLE2_COMMIT", "unknown")
hardware = f"{os.cpu_count()} cores ({cpu}), {platform.system()}, no GPU used"

lines = []
lines.append(f"### {task}, {scale} scale\n")
lines.append(f"Measured {datetime.date.today().isoformat()} at commit {commit} on {hardware}. "
             f"{steps} training steps per model (batch 8, {model}), "
             f"{episodes} evaluation episodes per operation from seed {eval_seed} on "
             f"(never trained on), the same seeds and reachable states for both methods. "
             f"Mean success over operations, as the paper reports.\n")
header = "| task | method | " + " | ".join(f"{per_op.get(n, '?')} demos/op ({n} seeds)" for n in columns) + " |"
lines.append(header)
lines.append("|" + "---|" * (2 + len(columns)))
for mode, label in methods:
    values = []
    for n in columns:
        r = cell.get((mode, n))
        values.append(f"{r['eval']['mean_success']:.3f}" if r else "-")
    lines.append(f"| {task} | {label} | " + " | ".join(values) + " |")
for mode, label in methods:
    values = []
    for n in columns:
        r = cell.get((mode, n))
        rolled = r and r["eval"].get("rollouts")
        values.append(f"{rolled['solved_fraction']:.2f} ({rolled['solved']}/{rolled['puzzles']})" if rolled else "-")
    lines.append(f"| {task}, whole puzzles solved | {label} | " + " | ".join(values) + " |")
lines.append("")
first = next((r["eval"].get("rollouts") for r in rows if r["eval"].get("rollouts")), None)
if first:
    to = "the job's goal" if first.get("to_goal") else "the farthest state (the job names no goal)"
    lines.append(f"Whole puzzles: the planner's shortest solution from the initial state to "
                 f"{to} (`{first['target']}`, {first['steps_per_puzzle']} steps), "
                 f"each step from the scene the previous one left; solved only if every step succeeds.\n")
lines.append("Per run: demos built (failed), training seconds, final loss and validation loss.\n")
lines.append("| method | seeds | demos | failed | train s | loss | validation |")
lines.append("|---|---|---|---|---|---|---|")
for mode, label in methods:
    for n in columns:
        r = cell.get((mode, n))
        if not r:
            continue
        t = r["train"]
        fmt = lambda v: "-" if v is None else f"{v:.3f}"
        lines.append(f"| {label} | {n} | {r['build']['demos']} | {r['build']['failed']} | "
                     f"{t['seconds']:.0f} | {fmt(t.get('loss'))} | {fmt(t.get('validation'))} |")
lines.append("")
chart = f"results/table2-{task}-{scale}.svg"
lines.append(f"![{task} {scale}]({chart})\n")
section = "\n".join(lines)

# The chart: grouped bars, one group per column, one bar per method.
os.makedirs(os.path.join(out_dir, "results"), exist_ok=True)
w, h, pad = max(120 * max(1, len(columns)) + 80, 420), 260, 40
bars = []
colours = {"smsl": "#3a7", "random-placement": "#c63"}
for gi, n in enumerate(columns):
    for mi, (mode, label) in enumerate(methods):
        r = cell.get((mode, n))
        v = r["eval"]["mean_success"] if r else 0.0
        x = pad + gi * 120 + mi * 44 + 10
        bh = v * (h - 2 * pad)
        bars.append(f'<rect x="{x}" y="{h - pad - bh:.1f}" width="40" height="{bh:.1f}" fill="{colours[mode]}"><title>{label}: {v:.3f}</title></rect>')
        bars.append(f'<text x="{x + 20}" y="{h - pad - bh - 4:.1f}" font-size="11" text-anchor="middle">{v:.2f}</text>')
    bars.append(f'<text x="{pad + gi * 120 + 54}" y="{h - pad + 16}" font-size="12" text-anchor="middle">{per_op.get(n, "?")} demos/op</text>')
legend = "".join(
    f'<rect x="{pad + i * 170}" y="8" width="12" height="12" fill="{colours[m]}"/><text x="{pad + i * 170 + 18}" y="19" font-size="12">{l}</text>'
    for i, (m, l) in enumerate(methods))
svg = (f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif">'
       f'<rect width="100%" height="100%" fill="white"/>{legend}'
       f'<line x1="{pad}" y1="{h - pad}" x2="{w - 10}" y2="{h - pad}" stroke="#333"/>'
       f'<text x="8" y="{pad}" font-size="11">1.0</text><text x="8" y="{h - pad}" font-size="11">0.0</text>'
       + "".join(bars) + f'<text x="{w / 2}" y="{h - 6}" font-size="12" text-anchor="middle">{task}: mean success</text></svg>\n')
with open(os.path.join(out_dir, chart), "w") as f:
    f.write(svg)

text = open(path).read() if os.path.exists(path) else "# Results\n\n"
begin, end = f"<!-- table2 {task} {scale} begin -->", f"<!-- table2 {task} {scale} end -->"
block = f"{begin}\n{section}\n{end}"
if begin in text:
    text = re.sub(re.escape(begin) + r".*?" + re.escape(end), lambda _: block, text, flags=re.S)
else:
    text = text.rstrip("\n") + "\n\n" + block + "\n"
with open(path, "w") as f:
    f.write(text)
print(section)
