#!/usr/bin/env python3
"""Plots and docs/results/README.md from the benchmark tables (run by scripts/report).

  report_plots.py [--results DIR] [--run-info FILE]   plots + README from DIR's CSVs
  report_plots.py --self-test                          asserts on the Pareto/recommendation logic

Inputs (columns as the benchmarks write them; extra columns are tolerated, missing ones are
named in the README's "Data issues"):
  visibility.csv      bench/visibility_bench --table   shadows: wrong-pixel fraction vs ms; rows
                      area_<shape> (samples / error_target knob), rows scale != 1 (acne check)
  views.csv           bench/views_bench --table        views: PSNR / coverage vs ms per frame
  preprocess.csv      bench/preprocess_bench --table   normals: ours vs OpenCV RgbdNormals
  preprocess_eps.csv  scripts/report (ε sweep: preprocess_bench --epsilon E, epsilon column added)

Conventions: every error axis is "lower is better" except PSNR and coverage (higher is better);
time is wall milliseconds as measured by the benchmark. A point is on the Pareto front when no
other point is at least as fast and at least as accurate and strictly better in one of the two.
The recommendation rule is stated in recommend() and printed with every recommendation.
"""
import csv
import json
import math
import os
import sys

# ---- Pure logic (no numpy / matplotlib: the self-test runs on a bare python3) ----------------


def _finite(x):
    return isinstance(x, (int, float)) and math.isfinite(x)


def pareto_front(points, higher_is_better=False):
    """Indices of the non-dominated (time, error) points, sorted by time.

    points: list of (time, value). With higher_is_better the value is maximised (PSNR).
    Points with a non-finite time or value are never on the front. Exact duplicates are all kept
    (neither dominates the other).
    """
    sign = -1.0 if higher_is_better else 1.0
    idx = [i for i, (t, v) in enumerate(points) if _finite(t) and _finite(v)]
    front = []
    for i in idx:
        ti, ei = points[i][0], sign * points[i][1]
        dominated = False
        for j in idx:
            if j == i:
                continue
            tj, ej = points[j][0], sign * points[j][1]
            if tj <= ti and ej <= ei and (tj < ti or ej < ei):
                dominated = True
                break
        if not dominated:
            front.append(i)
    front.sort(key=lambda i: (points[i][0], sign * points[i][1]))
    return front


def recommend(points, tol_abs=0.0, tol_rel=0.0, higher_is_better=False, time_tie=0.10):
    """The recommended point: index into points and a sentence stating the rule with numbers.

    Rule: let best be the best value; candidates are the points within tol = max(tol_abs,
    tol_rel * |best|) of it. Among them take the fastest; times within time_tie (relative) of that
    fastest count as ties (timing noise), broken by the better value, then the lower time.
    The chosen point is always on the Pareto front. Returns (None, reason) when no point is finite.
    """
    sign = -1.0 if higher_is_better else 1.0
    idx = [i for i, (t, v) in enumerate(points) if _finite(t) and _finite(v)]
    if not idx:
        return None, "no finite (time, value) point"
    best = min(sign * points[i][1] for i in idx)  # in "lower is better" units
    tol = max(tol_abs, tol_rel * abs(best))
    cand = [i for i in idx if sign * points[i][1] <= best + tol]
    tmin = min(points[i][0] for i in cand)
    fast = [i for i in cand if points[i][0] <= tmin * (1.0 + time_tie)]
    pick = min(fast, key=lambda i: (sign * points[i][1], points[i][0]))
    terms = ([("%g" % tol_abs)] if tol_abs else []) + (
        ["%g%% of the best" % (100 * tol_rel)] if tol_rel else [])
    tol_text = ("max(%s)" % ", ".join(terms)) if len(terms) > 1 else (terms[0] if terms else "0")
    rule = ("the fastest point whose value is within %s of the best value; times within %d%% of "
            "that fastest count as ties, broken by the better value" %
            (tol_text, round(100 * time_tie)))
    return pick, rule


def _median(vals):
    v = sorted(vals)
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def group_mean(rows, keys, fields):
    """Rows grouped by the tuple of keys; per group the mean of each error field and the median of
    each time field (name ending in "_ms": robust to load spikes on a shared machine), finite
    values only, and the row count. Returns an ordered list of (key_tuple, {field: value,
    '_n': count}); a field with no finite value is NaN."""
    groups = {}
    order = []
    for r in rows:
        k = tuple(r.get(c) for c in keys)
        if k not in groups:
            groups[k] = []
            order.append(k)
        groups[k].append(r)
    out = []
    for k in order:
        g = groups[k]
        agg = {"_n": len(g)}
        for f in fields:
            vals = [r.get(f) for r in g if _finite(r.get(f))]
            if not vals:
                agg[f] = float("nan")
            elif f.endswith("_ms"):
                agg[f] = _median(vals)
            else:
                agg[f] = sum(vals) / len(vals)
        out.append((k, agg))
    return out


def knob_effects(groups, knobs, pick, value, time, higher_is_better=False):
    """What changing one knob of the recommended configuration costs or buys.

    groups: list of (key_tuple, aggregates) as group_mean returns; pick: index of the recommended
    group. For each knob and each other value of it, the configuration equal to the pick except
    for that knob is looked up; returns {knob: [(other_value, delta_value, time_ratio)]} where
    delta_value = other - pick (positive = better when higher_is_better) and time_ratio =
    other / pick (inf when the pick's time is 0). Missing combinations are skipped.
    """
    base_key, base = groups[pick]
    out = {}
    for ki, knob in enumerate(knobs):
        eff = []
        for k, g in groups:
            if k[ki] == base_key[ki] or any(k[j] != base_key[j] for j in range(len(knobs))
                                            if j != ki):
                continue
            if not (_finite(g[value]) and _finite(base[value]) and _finite(g[time])):
                continue
            ratio = g[time] / base[time] if base[time] > 0 else float("inf")
            eff.append((k[ki], g[value] - base[value], ratio))
        if eff:
            out[knob] = eff
    return out


def infer_knobs(rows, columns, known_keys, known_metrics):
    """Columns not in known_keys/known_metrics that still vary between rows sharing the known keys
    and look like settings (text, or few distinct integer values): returned as extra knobs, so that
    distinct settings are not averaged together. Returns (extra_knobs, ignored_extra_columns)."""
    extra = [c for c in columns if c not in known_keys and c not in known_metrics]
    knobs, ignored = [], []
    for c in extra:
        vals = [r.get(c) for r in rows]
        distinct = set(vals)
        by_key = {}
        varies = False
        for r in rows:
            k = tuple(r.get(x) for x in known_keys)
            if k in by_key and by_key[k] != r.get(c):
                varies = True
                break
            by_key[k] = r.get(c)
        text = any(isinstance(v, str) for v in vals)
        few_ints = len(distinct) <= 12 and all(_finite(v) and float(v).is_integer() for v in vals)
        if varies and (text or few_ints or c.endswith(("samples", "target", "bound", "fill"))):
            knobs.append(c)
        else:
            ignored.append(c)
    return knobs, ignored


def self_test():
    # Pareto front, minimised error.
    pts = [(1, 5), (2, 3), (3, 4), (4, 1), (2, 3), (5, 1), (float("nan"), 0)]
    f = pareto_front(pts)
    assert f == [0, 1, 4, 3], f  # (3,4) dominated by (2,3); (5,1) by (4,1); NaN never
    # Maximised value (PSNR).
    f = pareto_front([(1, 20), (2, 30), (3, 25), (4, 31)], higher_is_better=True)
    assert f == [0, 1, 3], f
    assert pareto_front([]) == []
    assert pareto_front([(1, float("inf"))]) == []
    # Recommendation: within 10 % of the best error 1.0 -> candidates 1.0 (t=4), 1.05 (t=6);
    # fastest candidate t=4.
    pts = [(1, 5.0), (2, 3.0), (4, 1.05), (6, 1.0)]
    i, rule = recommend(pts, tol_rel=0.10)
    assert i == 2, i
    assert "10% of the best" in rule, rule
    # Time ties: t=4.0 and t=4.3 are within 10 %: the lower error wins.
    i, _ = recommend([(4.0, 1.08), (4.3, 1.0), (9, 0.99)], tol_rel=0.10)
    assert i == 1, i
    # Absolute tolerance, maximised PSNR: best 30 dB, within 0.5 dB -> 29.6 at t=2.
    i, _ = recommend([(1, 25.0), (2, 29.6), (8, 30.0)], tol_abs=0.5, higher_is_better=True)
    assert i == 1, i
    # The pick is always on the Pareto front (random clouds, fixed seed).
    import random
    rng = random.Random(7)
    for _ in range(200):
        pts = [(rng.uniform(1, 100), rng.uniform(0, 10)) for _ in range(rng.randint(1, 12))]
        hib = rng.random() < 0.5
        i, _ = recommend(pts, tol_rel=rng.uniform(0, 0.5), higher_is_better=hib)
        assert i in pareto_front(pts, higher_is_better=hib), (pts, i)
    assert recommend([(float("nan"), 1.0)])[0] is None
    # Grouping and knob inference.
    rows = [{"a": "x", "k": 1, "t": 1.0}, {"a": "x", "k": 2, "t": 3.0},
            {"a": "y", "k": 1, "t": 5.0}]
    g = group_mean(rows, ["a"], ["t"])
    assert g[0][0] == ("x",) and g[0][1]["t"] == 2.0 and g[0][1]["_n"] == 2, g
    g = group_mean([{"a": 1, "x_ms": 1.0, "e": 1.0}, {"a": 1, "x_ms": 2.0, "e": 2.0},
                    {"a": 1, "x_ms": 30.0, "e": 6.0}], ["a"], ["x_ms", "e", "none"])
    assert g[0][1]["x_ms"] == 2.0 and g[0][1]["e"] == 3.0 and g[0][1]["none"] != g[0][1]["none"]
    assert _median([4.0, 1.0, 3.0, 2.0]) == 2.5
    knobs, ignored = infer_knobs(rows, ["a", "k", "t"], ["a"], ["t"])
    assert knobs == ["k"] and ignored == [], (knobs, ignored)
    knobs, ignored = infer_knobs(rows, ["a", "k", "t", "z"], ["a", "k"], ["t"])
    assert knobs == [] and ignored == ["z"], (knobs, ignored)
    # Knob effects: pick (a=x, c=1); c -> 0 costs 2 and takes 3x the time; a -> y gains 1 at 4x.
    groups = [(("x", 1), {"v": 30.0, "t": 10.0}), (("x", 0), {"v": 28.0, "t": 30.0}),
              (("y", 1), {"v": 31.0, "t": 40.0}), (("y", 0), {"v": 0.0, "t": 1.0})]
    eff = knob_effects(groups, ["a", "c"], 0, "v", "t", higher_is_better=True)
    assert eff == {"a": [("y", 1.0, 4.0)], "c": [(0, -2.0, 3.0)]}, eff
    # CSV parsing: numbers become floats, text stays text, empty cells become None.
    assert _parse("1.5") == 1.5 and _parse("nan") != _parse("nan") and _parse("ab") == "ab"
    assert _parse("") is None
    # Acne rows: the most-references full-resolution shadow-ray rows per (scene, light), sorted
    # by scale; area lights, simplified meshes, shadow maps and rows without acne are left out.
    vr = [dict(method="shadow_rays", scene="s", light="point", references=4, simplify=0,
               scale=sc, false_shadow=0.002, acne=a, acne_same_object=0.001)
          for sc, a in ((10000, 0.0003), (0.001, 0.0001), (1, 0.0002))]
    vr += [dict(method="shadow_rays", scene="s", light="point", references=2, simplify=0,
                scale=1, acne=0.9), dict(method="shadow_rays", scene="s", light="point",
                references=4, simplify=0.5, scale=1, acne=0.9),
           dict(method="shadow_map", scene="s", light="point", references=4, acne=None),
           dict(method="shadow_rays", scene="s", light="area", references=4, simplify=0,
                acne=None)]
    ac = acne_rows(vr)
    assert list(ac) == [("s", "point")] and [x[0] for x in ac[("s", "point")]] == [
        0.001, 1, 10000], ac
    assert "NOT met" not in "".join(acne_section(vr)) and "worst 0.0300 %" in "".join(
        acne_section(vr)), acne_section(vr)
    # Area knob rows: grouped by light, samples and target; time is the median.
    kr = [dict(method="shadow_rays", light="area_disk", samples=16, error_target=0, wrong=w,
               mean_abs_error=m, time_ms=t, error_estimate=0) for w, m, t in
          ((0.01, 0.02, 10.0), (0.03, 0.04, 30.0), (0.02, 0.03, 11.0))]
    kr.append(dict(method="shadow_map", light="area_disk", samples=1, error_target=0,
                   wrong=0.5, mean_abs_error=0.5, time_ms=1.0, error_estimate=0))
    k = area_knob_rows(kr)
    assert list(k) == ["area_disk"] and len(k["area_disk"]) == 1, k
    s_, tg, w, m, ms, _ = k["area_disk"][0]
    assert s_ == 16 and tg == 0 and abs(w - 0.02) < 1e-12 and abs(m - 0.03) < 1e-12 and ms == 11.0
    print("report_plots self-test: ok")


# ---- Tables ------------------------------------------------------------------------------------


def _parse(s):
    s = s.strip()
    if s == "":
        return None
    try:
        v = float(s)
    except ValueError:
        return s
    return int(v) if v.is_integer() and "." not in s and "e" not in s.lower() else v


class Table:
    """A CSV as a list of dicts (numbers parsed) plus its column order; issues collects problems."""

    def __init__(self, path, issues):
        self.path, self.rows, self.columns, self.ok = path, [], [], False
        self.name = os.path.basename(path)
        if not os.path.exists(path):
            issues.append("`%s` is missing: its section is skipped." % self.name)
            return
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            self.columns = list(reader.fieldnames or [])
            for r in reader:
                self.rows.append({k: _parse(v or "") for k, v in r.items() if k is not None})
        if not self.rows:
            issues.append("`%s` has no rows: its section is skipped." % self.name)
            return
        self.ok = True

    def require(self, cols, issues, what):
        missing = [c for c in cols if c not in self.columns]
        if missing:
            issues.append("`%s`: expected column(s) %s missing: %s skipped." %
                          (self.name, ", ".join("`%s`" % c for c in missing), what))
        return not missing

    def values(self, col):
        seen = []
        for r in self.rows:
            if r.get(col) not in seen:
                seen.append(r.get(col))
        return seen


def fmt(v, digits=4):
    if v is None:
        return ""
    if isinstance(v, float):
        if not math.isfinite(v):
            return "nan"
        if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5):
            return "%.3g" % v
        return ("%%.%dg" % digits) % v
    return str(v)


def md_table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        out.append("| " + " | ".join(fmt(x) for x in r) + " |")
    return "\n".join(out)


def md_csv(table, limit=None):
    rows = table.rows if limit is None else table.rows[:limit]
    return md_table(table.columns, [[r.get(c) for c in table.columns] for r in rows])


def details(summary, body):
    return "<details><summary>%s</summary>\n\n%s\n\n</details>" % (summary, body)


# ---- Plotting helpers ----------------------------------------------------------------------------


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def draw_front(ax, pts, higher_is_better=False, label="Pareto front"):
    """Marks the Pareto front of pts: a step line through the front and ringed points."""
    f = pareto_front(pts, higher_is_better)
    if not f:
        return f
    xs = [pts[i][0] for i in f]
    ys = [pts[i][1] for i in f]
    ax.step(xs, ys, where="post", color="black", lw=1.0, alpha=0.7, zorder=1, label=label)
    ax.scatter(xs, ys, s=120, facecolors="none", edgecolors="black", lw=1.2, zorder=3)
    return f


def mark_pick(ax, pt):
    ax.scatter([pt[0]], [pt[1]], s=260, marker="*", color="gold", edgecolors="black", zorder=4,
               label="recommended")


COLORS = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
          "tab:gray", "tab:olive", "tab:cyan"]
MARKERS = ["o", "s", "^", "D", "v", "P", "X", "<", ">", "h"]


def dedup_legend(ax, **kw):
    h, l = ax.get_legend_handles_labels()
    seen = {}
    for hh, ll in zip(h, l):
        seen.setdefault(ll, hh)
    ax.legend(seen.values(), seen.keys(), **kw)


def config_label(knobs, key):
    return ", ".join("%s=%s" % (k, fmt(v)) for k, v in zip(knobs, key))


# ---- Shadows -------------------------------------------------------------------------------------

VIS_KEYS = ["scene", "light", "method", "references", "resolution"]
VIS_OPTIONAL_KNOBS = ["simplify", "samples", "area_samples", "error_target", "target"]
VIS_METRICS = ["wrong_edge", "wrong_elsewhere", "time_ms", "facing_pixels", "rays",
               "mean_abs_error", "error_estimate", "false_shadow", "acne", "acne_same_object",
               "shadow_triangles"]
ACNE_TARGET = 0.0005  # issue 4: self-shadowing <= 0.05 % at scales 1e-3, 1 and 1e4
SHADOW_TOL = dict(tol_rel=0.10, tol_abs=0.001)  # 10 % of the best or 0.1 percentage point
SHADOW_UNITS = " (value: wrong-pixel fraction; 0.001 = 0.1 percentage point)"


def _effects_text(eff, unit, scale=1.0):
    parts = []
    for knob, lst in eff.items():
        for val, dv, ratio in lst:
            parts.append("%s=%s: %+.3g %s, time x%.2g" % (knob, fmt(val), scale * dv, unit, ratio))
    return "; ".join(parts)


def shadows(t, outdir, issues, recs):
    md = ["## Shadows (visibility)", ""]
    if not t.ok or not t.require(VIS_KEYS + ["wrong_edge", "wrong_elsewhere", "time_ms"], issues,
                                 "shadow plots"):
        return md + ["_No data._", ""]
    for r in t.rows:
        r["wrong"] = (r["wrong_edge"] or 0.0) + (r["wrong_elsewhere"] or 0.0)
    # Rows of a scaled scene (column `scale` != 1) are the acne check: they go to their own table
    # below, not into the plots and averages (each configuration once, at scale 1).
    all_rows = t.rows
    scaled = [r for r in all_rows if _finite(r.get("scale")) and r["scale"] != 1]
    t.rows = [r for r in all_rows if r not in scaled]
    opt = [c for c in VIS_OPTIONAL_KNOBS if c in t.columns]
    extra, ignored = infer_knobs(t.rows, t.columns, VIS_KEYS + opt, VIS_METRICS + ["scale"])
    if ignored:
        issues.append("`%s`: extra column(s) %s not plotted." %
                      (t.name, ", ".join("`%s`" % c for c in ignored)))
    if extra:
        issues.append("`%s`: column(s) %s vary between otherwise equal rows: treated as knobs." %
                      (t.name, ", ".join("`%s`" % c for c in extra)))
    ours_knobs = opt + extra  # settings of the shadow-ray pass (simplification, area samples, ...)
    rays = [r for r in t.rows if r["method"] == "shadow_rays"]
    varied = [k for k in ours_knobs if len(set(r.get(k) for r in rays)) > 1]
    knobs = ["method", "resolution"] + ours_knobs
    label_knobs = ["method", "resolution"] + varied
    lights, scenes, refs = t.values("light"), t.values("scene"), t.values("references")
    plt = _plt()
    fig, axes = plt.subplots(len(lights), len(scenes), figsize=(5.2 * len(scenes),
                                                                 3.9 * len(lights)), squeeze=False)
    for li, light in enumerate(lights):
        for si, scene in enumerate(scenes):
            ax = axes[li][si]
            for ci, count in enumerate(refs):
                c = COLORS[ci % len(COLORS)]
                rows = [r for r in t.rows if r["light"] == light and r["scene"] == scene and
                        r["references"] == count]
                pts = [(r["time_ms"], 100 * r["wrong"]) for r in rows]
                for r, p in zip(rows, pts):
                    ray = r["method"] == "shadow_rays"
                    ax.scatter([p[0]], [p[1]], color=c, marker="o" if ray else "s", s=30,
                               zorder=2, label="%s, %s refs" % ("rays" if ray else "map", count))
                    txt = "" if ray else "%d" % r["resolution"]
                    txt += "".join(" %s=%s" % (k[:4], fmt(r.get(k))) for k in varied if ray)
                    if txt.strip():
                        ax.annotate(txt.strip(), p, fontsize=6, xytext=(3, 2),
                                    textcoords="offset points")
                f = pareto_front(pts)
                if f:
                    ax.step([pts[i][0] for i in f], [pts[i][1] for i in f], where="post",
                            color=c, lw=1.0, alpha=0.8, zorder=1,
                            label="Pareto front, %s refs" % count)
                    ax.scatter([pts[i][0] for i in f], [pts[i][1] for i in f], s=110,
                               facecolors="none", edgecolors="black", lw=1.0, zorder=3)
            ax.set_xscale("log")
            ax.set_title("%s, %s light" % (scene, light), fontsize=10)
            ax.set_xlabel("time (ms, all references)")
            ax.set_ylabel("wrong lit/shadowed pixels (%)")
            ax.grid(True, which="both", alpha=0.3)
            if li == 0 and si == 0:
                dedup_legend(ax, fontsize=6)
    fig.suptitle("Shadows: wrong-pixel fraction vs time (circles: shadow rays, squares: shadow-map "
                 "baseline labelled by map resolution; colour: reference count; ringed: Pareto "
                 "front per reference count)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(os.path.join(outdir, "shadows.png"), dpi=90)
    plt.close(fig)

    md += ["Error: fraction of light-facing reference pixels whose visibility differs from the "
           "ground truth (`wrong_edge + wrong_elsewhere`); time: the whole pass over all "
           "references (shadow map: build + lookups). The shadow map is the baseline; the "
           "Pareto front is drawn per reference count.", "", "![shadows](shadows.png)", ""]
    md += ["### Averaged over scenes and reference counts", ""]
    for light in lights:
        rows = [r for r in t.rows if r["light"] == light]
        groups = group_mean(rows, knobs, ["wrong", "time_ms"])
        pts = [(g["time_ms"], g["wrong"]) for _, g in groups]
        front = set(pareto_front(pts))
        table = []
        for i, (k, g) in enumerate(groups):
            kv = dict(zip(knobs, k))
            table.append([config_label(label_knobs, [kv[v] for v in label_knobs]),
                          100 * g["wrong"], g["time_ms"], g["_n"], "front" if i in front else ""])
        md += ["**%s light**" % light, "",
               md_table(["configuration", "wrong (%)", "time (ms)", "rows", ""], table), ""]
        ray_i = [i for i, (k, _) in enumerate(groups) if k[0] == "shadow_rays"]
        map_i = [i for i, (k, _) in enumerate(groups) if k[0] == "shadow_map"]
        ray_best = None
        if ray_i:
            sub = [pts[i] for i in ray_i]
            j, rule = recommend(sub, **SHADOW_TOL)
            ray_best = ray_i[j]
            g = groups[ray_best][1]
            if varied:
                kv = dict(zip(knobs, groups[ray_best][0]))
                sub_groups = [groups[i] for i in ray_i]
                eff = knob_effects(sub_groups, knobs, j, "wrong", "time_ms")
                recs.append(("shadow rays, %s light: %s" % (light, ", ".join(varied)),
                             config_label(varied, [kv[v] for v in varied]),
                             "%.3f %% wrong at %.1f ms; other values: %s" %
                             (100 * g["wrong"], g["time_ms"],
                              _effects_text(eff, "pp wrong", 100) or "none matched"),
                             rule + SHADOW_UNITS))
        if map_i:
            sub = [pts[i] for i in map_i]
            j, rule = recommend(sub, **SHADOW_TOL)
            g = groups[map_i[j]][1]
            kv = dict(zip(knobs, groups[map_i[j]][0]))
            cmp = ""
            if ray_best is not None:
                gr = groups[ray_best][1]
                cmp = ("; shadow rays: %.3f %% wrong at %.1f ms (%s)" %
                       (100 * gr["wrong"], gr["time_ms"],
                        "on the front" if ray_best in front else "dominated by a shadow map"))
            recs.append(("shadow-map baseline, %s light: resolution" % light,
                         "%d" % kv["resolution"],
                         "%.3f %% wrong at %.1f ms%s" % (100 * g["wrong"], g["time_ms"], cmp),
                         rule + SHADOW_UNITS))
    if not varied:
        have = ", ".join("`%s`" % c for c in ours_knobs) or "none"
        recs.append(("shadow rays: simplification bound, area-light samples / error target", "—",
                     "not varied in `%s` (setting columns present: %s; none varies across the "
                     "shadow-ray rows): nothing to choose from yet" % (t.name, have), None))
    md += area_knob_section(t.rows, outdir)
    md += acne_section(all_rows)
    t.rows = all_rows
    md += [details("Full table `%s` (%d rows)" % (t.name, len(t.rows)), md_csv(t)), ""]
    return md


def area_knob_rows(rows):
    """Shadow-ray rows of the area-light knob (light named area_<shape>), grouped by light:
    {light: [(samples, error_target, wrong, mean_abs_error, time_ms, error_estimate)]}, averaged
    over scenes and reference counts (time: median)."""
    rows = [r for r in rows if r.get("method") == "shadow_rays" and
            str(r.get("light", "")).startswith("area_")]
    out = {}
    for (light, samples, target), g in group_mean(
            rows, ["light", "samples", "error_target"],
            ["wrong", "mean_abs_error", "time_ms", "error_estimate"]):
        out.setdefault(light, []).append((samples, target, g["wrong"], g["mean_abs_error"],
                                          g["time_ms"], g["error_estimate"]))
    return out


def area_knob_plot(knob, outdir):
    """area_lights.png: mean absolute visibility error against time per area-light shape, one
    series for the exact passes (by sample count) and one for the adaptive error targets; the
    Pareto front over both marked. Returns the file name, or None when nothing to plot."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(knob), figsize=(5.2 * len(knob), 4.2), squeeze=False)
    for ax, (light, lst) in zip(axes[0], knob.items()):
        pts = [(ms, mae) for _s, _t, _w, mae, ms, _e in lst]
        for (s, tg, _w, mae, ms, _e), p in zip(lst, pts):
            adaptive = _finite(tg) and tg > 0
            ax.scatter([p[0]], [p[1]], color="tab:orange" if adaptive else "tab:blue",
                       marker="^" if adaptive else "o", s=34, zorder=2,
                       label="error target" if adaptive else "exact, N samples")
            ax.annotate(("t=%s" % fmt(tg)) if adaptive else ("N=%s" % fmt(s)), p, fontsize=6,
                        xytext=(3, 2), textcoords="offset points")
        draw_front(ax, pts)
        ax.set_xscale("log")
        ax.set_title(light, fontsize=10)
        ax.set_xlabel("time (ms, all references)")
        ax.set_ylabel("mean |V - V_true|")
        ax.grid(True, which="both", alpha=0.3)
        dedup_legend(ax, fontsize=7)
    fig.suptitle("Area lights: visibility error against time (samples and adaptive error target; "
                 "black: Pareto front)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    fig.savefig(os.path.join(outdir, "area_lights.png"), dpi=90)
    plt.close(fig)
    return "area_lights.png"


def area_knob_section(rows, outdir=None):
    knob = area_knob_rows(rows)
    if not knob:
        return []
    md = ["### Area lights: samples and error target against time", "",
          "Rows `area_<shape>`: the shadow-ray pass with `samples` strata and (when > 0) the "
          "adaptive error target, against a 256-sample truth on the true geometry; wrong = "
          "|V - V_true| > 0.25; MAE = mean |V - V_true| over light-facing pixels; estimate = the "
          "pass's own mean standard error. Averaged over scenes (time: median).", ""]
    if outdir is not None and area_knob_plot(knob, outdir):
        md += ["![area lights](area_lights.png)", ""]
    for light, lst in knob.items():
        table = [[s, tg, 100 * w, mae, ms, est] for s, tg, w, mae, ms, est in lst]
        md += ["**%s**" % light, "",
               md_table(["samples", "error target", "wrong (%)", "MAE", "time (ms)",
                         "error estimate"], table), ""]
    return md


def acne_rows(rows):
    """Acne check rows: shadow rays with an acne measurement, grouped by (scene, light), one
    entry per scale: {(scene, light): [(scale, false_shadow, acne, acne_same_object)]} from the
    4-reference full-resolution rows (simplify 0, plain light kinds)."""
    sel = [r for r in rows if r.get("method") == "shadow_rays" and _finite(r.get("acne")) and
           (r.get("simplify") in (0, None)) and not str(r.get("light", "")).startswith("area")]
    if not sel:
        return {}
    most = max(r.get("references") or 0 for r in sel)
    out = {}
    for r in sel:
        if (r.get("references") or 0) != most:
            continue
        out.setdefault((r["scene"], r["light"]), []).append(
            (r.get("scale", 1), r.get("false_shadow"), r["acne"], r.get("acne_same_object")))
    for v in out.values():
        v.sort(key=lambda x: x[0] if _finite(x[0]) else 1)
    return out


def acne_section(rows):
    ac = acne_rows(rows)
    if not ac:
        return []
    table, worst = [], 0.0
    for (scene, light), lst in ac.items():
        for scale, fs, acne, same in lst:
            worst = max(worst, acne)
            table.append([scene, light, scale, 100 * (fs or 0), 100 * acne, 100 * (same or 0)])
    verdict = "met" if worst <= ACNE_TARGET else "NOT met"
    return ["### Acne (self-shadowing) at scene scales 1e-3, 1, 1e4", "",
            "False shadow: light-facing pixels the truth lights and the pass shadows (edge band "
            "included). Acne: those whose blocking hit is within 2 pixel footprints of the ray's "
            "origin; same object: those blocked by the pixel's own true object at any distance. "
            "Most references, full-resolution shadow meshes. Target acne <= %.2f %%: %s (worst "
            "%.4f %%)." % (100 * ACNE_TARGET, verdict, 100 * worst), "",
            md_table(["scene", "light", "scale", "false shadow (%)", "acne (%)",
                      "same object (%)"], table), ""]


# ---- Views ---------------------------------------------------------------------------------------

VIEW_KEYS = ["scene", "mode", "refs", "resolution", "view", "cache"]
VIEW_OPTIONAL_KNOBS = ["splat", "hole_fill", "fill", "splat_radius"]
VIEW_METRICS = ["psnr", "ssim", "coverage", "ms_per_frame"]
VIEW_TOL = dict(tol_abs=0.5)  # dB
COVERAGE_SLACK = 0.01  # configurations covering less than (best - 1 %) are not recommended


def views(t, outdir, issues, recs):
    md = ["## Views", ""]
    if not t.ok or not t.require(VIEW_KEYS + ["psnr", "coverage", "ms_per_frame"], issues,
                                 "view plots"):
        return md + ["_No data._", ""]
    opt = [c for c in VIEW_OPTIONAL_KNOBS if c in t.columns]
    extra, ignored = infer_knobs(t.rows, t.columns, VIEW_KEYS + opt, VIEW_METRICS)
    if ignored:
        issues.append("`%s`: extra column(s) %s not plotted." %
                      (t.name, ", ".join("`%s`" % c for c in ignored)))
    if extra:
        issues.append("`%s`: column(s) %s vary between otherwise equal rows: treated as knobs." %
                      (t.name, ", ".join("`%s`" % c for c in extra)))
    style_knobs = ["mode", "cache"] + opt + extra  # colour
    scenes, view_names, resolutions = t.values("scene"), t.values("view"), t.values("resolution")
    styles = []
    for r in t.rows:
        k = tuple(r.get(c) for c in style_knobs)
        if k not in styles:
            styles.append(k)
    plt = _plt()
    for metric, fname, ylabel in (("psnr", "views.png", "PSNR (dB)"),
                                  ("coverage", "views_coverage.png", "coverage (fraction)")):
        fig, axes = plt.subplots(len(scenes), len(view_names),
                                 figsize=(6.2 * len(view_names), 4.6 * len(scenes)),
                                 squeeze=False)
        for si, scene in enumerate(scenes):
            for vi, vn in enumerate(view_names):
                ax = axes[si][vi]
                rows = [r for r in t.rows if r["scene"] == scene and r["view"] == vn]
                pts = [(r["ms_per_frame"], r[metric]) for r in rows]
                for r, p in zip(rows, pts):
                    k = tuple(r.get(c) for c in style_knobs)
                    c = COLORS[styles.index(k) % len(COLORS)]
                    m = MARKERS[resolutions.index(r["resolution"]) % len(MARKERS)]
                    ax.scatter([p[0]], [p[1]], color=c, marker=m, s=34, zorder=2,
                               label=config_label(style_knobs, k))
                    ax.scatter([], [], color="gray", marker=m, label="%d px" % r["resolution"])
                    ax.annotate("%d" % r["refs"], p, fontsize=6, xytext=(3, 2),
                                textcoords="offset points")
                draw_front(ax, pts, higher_is_better=True)
                ax.set_xscale("log")
                ax.set_title("%s, %s view" % (scene, vn), fontsize=10)
                ax.set_xlabel("ms per frame")
                ax.set_ylabel(ylabel)
                ax.grid(True, which="both", alpha=0.3)
                if si == 0 and vi == 0:
                    dedup_legend(ax, fontsize=7)
        fig.suptitle("Views: %s vs frame time (colour: mode/cache, marker: resolution, label: "
                     "reference count; black: Pareto front)" % metric, fontsize=11)
        fig.tight_layout(rect=(0, 0, 1, 0.96))
        fig.savefig(os.path.join(outdir, fname), dpi=90)
        plt.close(fig)
    md += ["PSNR over the frame's valid pixels and coverage of the true foreground, against the "
           "median frame time (the §4.5 cache is built once per light change, not per frame). "
           "Labels: number of references.", "", "![views](views.png)", "",
           "![coverage](views_coverage.png)", ""]
    knobs = ["mode", "cache", "refs"] + opt + extra
    md += ["### Averaged over scenes and views, per resolution", ""]
    for res in resolutions:
        rows = [r for r in t.rows if r["resolution"] == res]
        groups = group_mean(rows, knobs, ["psnr", "coverage", "ms_per_frame", "ssim"])
        best_cov = max(g["coverage"] for _, g in groups if _finite(g["coverage"]))
        pts = [(g["ms_per_frame"], g["psnr"] if g["coverage"] >= best_cov - COVERAGE_SLACK
                else float("nan")) for _, g in groups]
        front = set(pareto_front([(g["ms_per_frame"], g["psnr"]) for _, g in groups], True))
        pick, rule = recommend(pts, higher_is_better=True, **VIEW_TOL)
        table = []
        for i, (k, g) in enumerate(groups):
            table.append([config_label(knobs, k), g["psnr"], g.get("ssim"), g["coverage"],
                          g["ms_per_frame"], ("front" if i in front else "") +
                          (" **recommended**" if i == pick else "")])
        md += ["**%d px**" % res, "",
               md_table(["configuration", "PSNR (dB)", "SSIM", "coverage", "ms/frame", ""],
                        table), ""]
        if pick is not None:
            k, g = groups[pick]
            best = max(p[1] for p in pts if _finite(p[1]))
            recs.append(("views at %d px" % res, config_label(knobs, k),
                         "%.2f dB, coverage %.4f at %.1f ms/frame (best eligible %.2f dB)" %
                         (g["psnr"], g["coverage"], g["ms_per_frame"], best),
                         "only configurations with coverage >= the best coverage - %g are "
                         "eligible; then %s (value: PSNR in dB)" % (COVERAGE_SLACK, rule)))
            eff = knob_effects(groups, knobs, pick, "psnr", "ms_per_frame", higher_is_better=True)
            cov = knob_effects(groups, knobs, pick, "coverage", "ms_per_frame")
            parts = []
            for knob, lst in eff.items():
                for (val, dv, ratio), (_, dc, _) in zip(lst, cov.get(knob, [])):
                    parts.append("%s=%s: %+.2f dB, coverage %+.4f, time x%.2g" %
                                 (knob, fmt(val), dv, dc, ratio))
            if parts:
                recs.append(("views at %d px: one knob changed" % res, "(as above)",
                             "; ".join(parts), None))
    # Resolution as a knob: best PSNR per resolution vs time.
    md += [details("Full table `%s` (%d rows)" % (t.name, len(t.rows)), md_csv(t)), ""]
    return md


# ---- Preprocessing -------------------------------------------------------------------------------

NORMAL_METHODS = [("ours", "normals_ms"), ("linemod", "linemod_ms"), ("fals", "fals_ms"),
                  ("sri", "sri_ms")]
NORMAL_TOL = dict(tol_rel=0.10, tol_abs=0.25)  # degrees
EPS_TOL = dict(tol_abs=0.01)  # in 1 - F1


def preprocessing(t, teps, outdir, issues, recs):
    md = ["## Preprocessing", ""]
    plt = _plt()
    # Normals: ours vs OpenCV RgbdNormals, p95 angular error in the interior (>= 2 px from a
    # discontinuity) against time, per resolution, averaged over each scene's references.
    if t.ok and t.require(["scene", "resolution", "ours_p95_interior", "normals_ms"], issues,
                          "normals plot"):
        resolutions = t.values("resolution")
        untimed = [m for m, tc in NORMAL_METHODS[1:] if tc not in t.columns and
                   "%s_p95_interior" % m in t.columns]
        if untimed:
            issues.append("`%s`: no time column for OpenCV normals (%s): they are drawn as "
                          "horizontal lines (error only) and not considered for the recommendation"
                          % (t.name, ", ".join("`%s_ms`" % m for m in untimed)))
        fig, axes = plt.subplots(1, len(resolutions), figsize=(6.2 * len(resolutions), 4.6),
                                 squeeze=False)
        for ri, res in enumerate(resolutions):
            ax = axes[0][ri]
            rows = [r for r in t.rows if r["resolution"] == res]
            table, names, mpts, untimed_err = [], [], [], {}
            for mi, (m, tc) in enumerate(NORMAL_METHODS):
                ec = "%s_p95_interior" % m
                if ec not in t.columns:
                    continue
                timed = tc in t.columns
                per_scene = group_mean(rows, ["scene"], [ec, "%s_med_interior" % m] +
                                       ([tc] if timed else []))
                for scene, g in per_scene:
                    table.append([m, scene[0], g["%s_med_interior" % m], g[ec],
                                  g[tc] if timed else float("nan")])
                mean_err = sum(g[ec] for _, g in per_scene) / len(per_scene)
                if not timed:
                    untimed_err[m] = mean_err
                    ax.axhline(mean_err, color=COLORS[mi], ls="--", lw=1.0,
                               label="%s, mean (time not measured)" % m)
                    continue
                xs = [g[tc] for _, g in per_scene]
                ys = [g[ec] for _, g in per_scene]
                ax.scatter(xs, ys, color=COLORS[mi], marker="o", s=16, alpha=0.5, zorder=2,
                           label="%s, per scene" % m)
                for (sc, _), x, y in zip(per_scene, xs, ys):
                    ax.annotate(sc[0], (x, y), fontsize=6, xytext=(3, 2),
                                textcoords="offset points")
                mp = (sum(xs) / len(xs), mean_err)
                ax.scatter([mp[0]], [mp[1]], color=COLORS[mi], marker="D", s=50, zorder=3,
                           label="%s, mean over scenes" % m)
                names.append(m)
                mpts.append(mp)
            draw_front(ax, mpts, label="Pareto front (means)")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_title("normals at %d px" % res, fontsize=10)
            ax.set_xlabel("ms per reference")
            ax.set_ylabel("p95 angular error, interior (deg)")
            ax.grid(True, which="both", alpha=0.3)
            dedup_legend(ax, fontsize=7)
            md += ["**Normals at %d px** (mean over each scene's references; interior: pixels "
                   ">= 2 px from a true discontinuity)" % res, "",
                   md_table(["method", "scene", "median interior (deg)", "p95 interior (deg)",
                             "ms"], table), ""]
            pick, rule = recommend(mpts, **NORMAL_TOL)
            if pick is not None:
                note = ""
                if untimed_err:
                    note = "; untimed OpenCV methods (not eligible), mean p95: " + ", ".join(
                        "%s %.2f°" % kv for kv in untimed_err.items())
                recs.append(("normals at %d px" % res, names[pick],
                             "mean p95 interior %.2f° at %.2f ms per reference%s" %
                             (mpts[pick][1], mpts[pick][0], note),
                             rule + " (value: p95 interior angular error in degrees)"))
        fig.suptitle("Normals: ours vs OpenCV RgbdNormals (black: Pareto front)", fontsize=11)
        fig.tight_layout(rect=(0, 0, 1, 0.94))
        fig.savefig(os.path.join(outdir, "preprocess_normals.png"), dpi=90)
        plt.close(fig)
        md += ["![normals](preprocess_normals.png)", ""]
        md += [details("Full table `%s` (%d rows)" % (t.name, len(t.rows)), md_csv(t)), ""]
    else:
        md += ["_No normals data._", ""]

    # ε sweep.
    md += ["### Segmentation threshold ε", ""]
    if teps.ok and teps.require(["epsilon", "scene", "f1", "preprocess_ms", "ours_p95_all"],
                                issues, "ε sweep plot"):
        scenes = teps.values("scene")
        eps = sorted(teps.values("epsilon"))
        fig, axes = plt.subplots(1, 2, figsize=(12.4, 4.6), squeeze=False)
        groups = group_mean(teps.rows, ["epsilon"], ["f1", "preprocess_ms", "ours_p95_all",
                                                      "segment_ms", "components"])
        groups.sort(key=lambda kg: kg[0][0])
        for ai, (metric, ylabel) in enumerate((("seg", "1 - F1 (split edges)"),
                                               ("ours_p95_all", "normals p95, all pixels (deg)"))):
            ax = axes[0][ai]
            for si, scene in enumerate(scenes):
                sg = group_mean([r for r in teps.rows if r["scene"] == scene], ["epsilon"],
                                ["f1", "preprocess_ms", "ours_p95_all"])
                sg.sort(key=lambda kg: kg[0][0])
                ys = [1 - g["f1"] if metric == "seg" else g[metric] for _, g in sg]
                xs = [g["preprocess_ms"] for _, g in sg]
                ax.plot(xs, ys, marker="o", ms=4, lw=0.8, color=COLORS[si], label=scene)
                for (k, _), x, y in zip(sg, xs, ys):
                    ax.annotate("%g" % k[0], (x, y), fontsize=6, xytext=(3, 2),
                                textcoords="offset points")
            pts = [(g["preprocess_ms"], 1 - g["f1"] if metric == "seg" else g[metric])
                   for _, g in groups]
            ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="D", color="black", lw=1.6,
                    label="mean over scenes")
            for (k, _), p in zip(groups, pts):
                ax.annotate("ε=%g" % k[0], p, fontsize=7, xytext=(4, -9),
                            textcoords="offset points")
            draw_front(ax, pts)
            if metric == "seg":
                pick, rule = recommend(pts, **EPS_TOL)
                if pick is not None:
                    mark_pick(ax, pts[pick])
                    g = groups[pick][1]
                    recs.append(("segmentation ε", "%g" % groups[pick][0][0],
                                 "mean F1 %.4f at %.2f ms per reference (best F1 %.4f); sweep %s "
                                 "at %s px" %
                                 (g["f1"], g["preprocess_ms"], max(gg["f1"] for _, gg in groups),
                                  ", ".join("%g" % e for e in eps),
                                  "/".join(str(x) for x in teps.values("resolution"))),
                                 rule + " (value: 1 - F1 of the split edges, mean over scenes)"))
            ax.set_xlabel("preprocess ms per reference (segment + mesh + normals)")
            ax.set_ylabel(ylabel)
            ax.grid(True, which="both", alpha=0.3)
            dedup_legend(ax, fontsize=7)
        fig.suptitle("Segmentation ε sweep (labels: ε; black: mean and its Pareto front)",
                     fontsize=11)
        fig.tight_layout(rect=(0, 0, 1, 0.94))
        fig.savefig(os.path.join(outdir, "preprocess_eps.png"), dpi=90)
        plt.close(fig)
        table = [[k[0], g["f1"], g["components"], g["ours_p95_all"], g["segment_ms"],
                  g["preprocess_ms"]] for k, g in groups]
        md += ["Split-edge F1 against the ground-truth discontinuities and normal error, mean over "
               "scenes and references, against preprocessing time.", "",
               "![eps](preprocess_eps.png)", "",
               md_table(["ε", "F1", "components", "normals p95 all (deg)", "segment ms",
                         "preprocess ms"], table), "",
               details("Full table `%s` (%d rows)" % (teps.name, len(teps.rows)), md_csv(teps)),
               ""]
    else:
        md += ["_No ε sweep data._", ""]
    return md


# ---- README --------------------------------------------------------------------------------------


def machine_section(info):
    m = info.get("machine", {})
    lines = ["## Machine", ""]
    if not m:
        return lines + ["_Unknown: no `run.json` (the CSVs were not produced by `scripts/report`)._",
                        ""]
    rows = [["date (UTC)", m.get("date", "?")], ["git commit", m.get("commit", "?")],
            ["CPU", m.get("cpu", "?")], ["nproc", m.get("nproc", "?")],
            ["load average at start (1/5/15 min)", m.get("load_start", "?")],
            ["load average at end", m.get("load_end", "?")], ["kernel", m.get("kernel", "?")]]
    lines += [md_table(["", ""], rows), ""]
    benches = info.get("benches", [])
    if benches:
        lines += ["Benchmark runs:", "",
                  md_table(["table", "command", "wall (s)", "status"],
                           [[b.get("csv"), "`%s`" % b.get("command"), b.get("seconds"),
                             b.get("status")] for b in benches]), ""]
    return lines


def write_readme(results, info, issues, recs, sections):
    variant = info.get("variant", "unknown")
    head = ["# Results: error against run time", "",
            "Generated by `scripts/report` — do not edit by hand. Variant: **%s**%s." %
            (variant, " (RELIGHT_REPORT_QUICK=1: reduced sizes and sweeps, a smoke run; rerun "
             "`scripts/report` without it for the full tables)" if variant == "quick" else ""),
            ""]
    if info.get("no_run"):
        head += ["_Plots and this file were regenerated with `--no-run` on %s from the existing "
                 "CSVs; the machine below is the one recorded for the benchmarks' last run "
                 "(if any)._" % info.get("regenerated", "?"), ""]
    body = head + machine_section(info)
    body += ["## Recommended defaults", "",
             "Each recommendation comes from the tables below by a stated rule (numbered under the "
             "table): the fastest point within a tolerance of the best error, timing ties broken "
             "by error; the chosen point is always on the Pareto front. Aggregates: errors are "
             "means, times are medians over the rows of a configuration.", ""]
    rules, rows = [], []
    for knob, value, reason, rule in recs:
        tag = ""
        if rule:
            if rule not in rules:
                rules.append(rule)
            tag = " (rule %d)" % (rules.index(rule) + 1)
        rows.append([knob, "**%s**" % value, reason + tag])
    body += [md_table(["knob", "recommended", "reason (computed from the data)"], rows)
             if rows else "_None: no data._", ""]
    if rules:
        body += ["Rules:", ""] + ["%d. %s." % (i + 1, r[0].upper() + r[1:])
                                  for i, r in enumerate(rules)] + [""]
    if issues:
        body += ["## Data issues", ""] + ["- " + s for s in issues] + [""]
    for s in sections:
        body += s
    with open(os.path.join(results, "README.md"), "w") as f:
        f.write("\n".join(body).rstrip() + "\n")


def main(argv):
    if "--self-test" in argv:
        self_test()
        return 0
    results = "docs/results"
    run_info = None
    for i, a in enumerate(argv):
        if a == "--results" and i + 1 < len(argv):
            results = argv[i + 1]
        if a == "--run-info" and i + 1 < len(argv):
            run_info = argv[i + 1]
    info = {}
    path = run_info or os.path.join(results, "run.json")
    if os.path.exists(path):
        with open(path) as f:
            info = json.load(f)
    if "--no-run" in argv:
        import datetime
        info["no_run"] = True
        info["regenerated"] = datetime.datetime.now(datetime.timezone.utc).strftime(
            "%Y-%m-%d %H:%M UTC")
    issues, recs = [], []
    for b in info.get("benches", []):
        if b.get("status") != "ok":
            issues.append("benchmark for `%s` did not finish (%s): the table is the previous one, "
                          "if any." % (b.get("csv"), b.get("status")))
    if os.path.exists(path):  # a CSV newer than run.json was written by someone else since
        import datetime
        for b in info.get("benches", []):
            csvp = os.path.join(results, b.get("csv", ""))
            if os.path.isfile(csvp) and os.path.getmtime(csvp) > os.path.getmtime(path) + 1:
                when = datetime.datetime.fromtimestamp(os.path.getmtime(csvp),
                                                       datetime.timezone.utc)
                issues.append("`%s` was rewritten at %s, after the run recorded above (another "
                              "run of its benchmark): its command and wall time do not apply." %
                              (b["csv"], when.strftime("%Y-%m-%d %H:%M UTC")))
    vis = Table(os.path.join(results, "visibility.csv"), issues)
    vw = Table(os.path.join(results, "views.csv"), issues)
    pre = Table(os.path.join(results, "preprocess.csv"), issues)
    eps = Table(os.path.join(results, "preprocess_eps.csv"), issues)
    sections = [shadows(vis, results, issues, recs), views(vw, results, issues, recs),
                preprocessing(pre, eps, results, issues, recs)]
    write_readme(results, info, issues, recs, sections)
    for s in issues:
        print("report: " + s.replace("`", ""), file=sys.stderr)
    print("report: wrote %s/README.md (%d recommendations)" % (results, len(recs)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
