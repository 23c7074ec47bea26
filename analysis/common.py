"""Shared helpers of the analysis scripts: model labels and colours, number
formatting, and writing tables as LaTeX (booktabs) and Markdown.

Reading the results directories of `revdmp experiment` / `revdmp sweep` and
the statistics (median, nearest-rank quantile, mean) are the package's
(revdmp.results, revdmp.stats; docs/python.md), so the scripts run with the
interpreter that has it, the repository's .venv/bin/python
(scripts/python_env.sh).
"""
import math
import os

MODEL_LABELS = {
    "demonstration": "demonstration",
    "reference": "transformed demo",
    "dmp": "DMP",
    "dmp_naive": "DMP naive",
    "dmp_pair": "DMP pair",
    "rdmp_single": "RDMP-1",
    "rdmp_two": "RDMP-2",
    "sd": "SD-DMP",
}
MODEL_ORDER = ["dmp", "dmp_naive", "dmp_pair", "rdmp_single", "rdmp_two", "sd"]
MODEL_COLORS = {
    "demonstration": "0.55",
    "reference": "0.35",
    "dmp": "#1f77b4",
    "dmp_naive": "#d62728",
    "dmp_pair": "#ff7f0e",
    "rdmp_single": "#9467bd",
    "rdmp_two": "#2ca02c",
    "sd": "#17becf",
}
DATASETS = [("data/", "shipped"), ("lasa/", "LASA"), ("robot3d/", "robot3d")]


def load_labels(results_dir):
    """Adds the strategies' labels from `revdmp models --json` (written by
    scripts/experiments.sh as RESULTS/models.json), so a registered model or
    strategy is labelled as its descriptor says; MODEL_LABELS stays the
    fallback for results directories written before it existed."""
    import json
    path = os.path.join(results_dir, "models.json")
    if not os.path.exists(path):
        return
    with open(path) as f:
        described = json.load(f)
    for s in described.get("strategies", []):
        MODEL_LABELS[s["name"]] = s["label"]
        if s["name"] not in MODEL_ORDER:
            MODEL_ORDER.append(s["name"])


def label(model):
    return MODEL_LABELS.get(model, model)


def dataset_of(demo):
    for prefix, name in DATASETS:
        if demo.startswith(prefix):
            return name
    return demo.split("/")[0]


def exists(*parts):
    return os.path.exists(os.path.join(*parts))


def fmt(v, digits=3, latex=False):
    """3 significant digits; inf and NaN spelled out."""
    if isinstance(v, str):
        return v
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "--" if latex else "-"
    if math.isinf(v):
        return r"$\infty$" if latex else "inf"
    if v == 0:
        return "0"
    a = abs(v)
    if a >= 1e4 or a < 1e-3:
        m, e = ("%.*e" % (digits - 1, v)).split("e")
        e = int(e)
        return (r"$%s{\times}10^{%d}$" % (m, e)) if latex else "%se%d" % (m, e)
    if isinstance(v, float) and v == int(v) and a < 1e4 and digits >= 3 and a >= 100:
        return "%d" % v
    s = "%.*g" % (digits, v)
    return s


class TableWriter:
    """One table, written as LaTeX booktabs (NAME.tex) and Markdown (NAME.md)."""

    def __init__(self, name, header, caption, align=None):
        self.name, self.header, self.caption = name, header, caption
        self.align = align or ("l" + "r" * (len(header) - 1))
        self.rows = []

    def add(self, cells):
        assert len(cells) == len(self.header), (self.name, cells)
        self.rows.append(cells)

    def write(self, out_dir):
        os.makedirs(out_dir, exist_ok=True)
        tex = [r"\begin{tabular}{%s}" % self.align, r"\toprule",
               " & ".join(_tex_escape(h) for h in self.header) + r" \\", r"\midrule"]
        for r in self.rows:
            tex.append(" & ".join(fmt(c, latex=True) if not isinstance(c, str) else _tex_escape(c) for c in r) + r" \\")
        tex += [r"\bottomrule", r"\end{tabular}"]
        with open(os.path.join(out_dir, self.name + ".tex"), "w") as f:
            f.write("\n".join(tex) + "\n")
        md = ["| " + " | ".join(self.header) + " |",
              "|" + "|".join("---" if a == "l" else "---:" for a in self.align) + "|"]
        for r in self.rows:
            md.append("| " + " | ".join(fmt(c) if not isinstance(c, str) else c for c in r) + " |")
        with open(os.path.join(out_dir, self.name + ".md"), "w") as f:
            f.write("**%s**\n\n" % self.caption + "\n".join(md) + "\n")
        return "\n".join(md)


def _tex_escape(s):
    if s.startswith("$") and s.endswith("$"):
        return s
    out = s
    for a, b in [("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"), ("#", r"\#")]:
        out = out.replace(a, b)
    return out
