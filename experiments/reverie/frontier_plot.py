"""The frontier figure and the goal check of issue #15:
  python frontier_plot.py OUT_STEM BASELINE/points.json OTHER/points.json ...
draws CIDEr-D (REVERIE v1 val_unseen) against Div-2 (training-trajectory subset), one curve per
model (greedy and the temperature sweep joined by a line, top-p as open markers, seed standard
deviations as error bars) to OUT_STEM.png and OUT_STEM.svg, and prints, for every point of the
other models, its CIDEr-D above (+) or below (-) the baseline's curve at the same Div-2 (linear
interpolation of the baseline's upper envelope) next to twice its seed std. Needs matplotlib."""
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ORDER = ["greedy", "t0.5", "t0.7", "t1.0", "p0.8", "p0.9", "p0.95"]


def load(p):
    d = json.loads(Path(p).read_text())
    d["name"] = Path(p).parent.name
    return d


def envelope(points):
    """The baseline's Pareto frontier (no other point has both more Div-2 and more CIDEr-D) as a
    function of Div-2, linear between its points and flat beyond its ends; with the larger seed
    std of the two points it falls between."""
    pts = sorted((p["div2"], p["cider"], p["cider_std"] or 0.0) for p in points)
    hull = []
    for x, y, e in pts:
        while hull and hull[-1][1] <= y:
            hull.pop()
        hull.append((x, y, e))

    def f(x):
        if x <= hull[0][0]:
            return hull[0][1], hull[0][2]
        for (x0, y0, e0), (x1, y1, e1) in zip(hull, hull[1:]):
            if x0 <= x <= x1:
                return y0 + (y1 - y0) * (x - x0) / (x1 - x0), max(e0, e1)
        return hull[-1][1], hull[-1][2]
    return f


def main(stem, base, *others):
    models = [load(base)] + [load(o) for o in others]
    fig, ax = plt.subplots(figsize=(8, 5.5))
    for i, m in enumerate(models):
        colour = f"C{i}"
        pts = {p["setting"]: p for p in m["points"]}
        line = [pts[s] for s in ["greedy", "t0.5", "t0.7", "t1.0"] if s in pts]
        ax.errorbar([p["div2"] for p in line], [p["cider"] for p in line],
                    xerr=[p["div2_std"] or 0 for p in line], yerr=[p["cider_std"] or 0 for p in line],
                    color=colour, marker="o", label=f"{m['name']} (greedy, T 0.5/0.7/1.0)")
        tp = [pts[s] for s in ["p0.8", "p0.9", "p0.95"] if s in pts]
        ax.errorbar([p["div2"] for p in tp], [p["cider"] for p in tp],
                    xerr=[p["div2_std"] or 0 for p in tp], yerr=[p["cider_std"] or 0 for p in tp],
                    color=colour, marker="s", mfc="none", ls="--", label=f"{m['name']} (top-p 0.8/0.9/0.95)")
        if "greedy" in pts:
            ax.annotate("greedy", (pts["greedy"]["div2"], pts["greedy"]["cider"]), fontsize=8,
                        xytext=(4, 4), textcoords="offset points", color=colour)
    ax.set_xlabel("Div-2 (distinct bigrams / words, REVERIE training-trajectory subset)")
    ax.set_ylabel("CIDEr-D (REVERIE v1 val_unseen, refs by id)")
    ax.set_title("Quality against diversity: known-goal speaker, MLE and adversarial variants")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    for ext in ("png", "svg"):
        fig.savefig(f"{stem}.{ext}", dpi=110)
    f = envelope(models[0]["points"])
    print("| model | decoding | Div-2 | CIDEr-D | baseline curve there | above (+) / below (-) | 2 x seed std (point; pooled with the curve's) |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for m in models[1:]:
        for p in sorted(m["points"], key=lambda p: ORDER.index(p["setting"])):
            ref, ref_std = f(p["div2"])
            own = p["cider_std"] or 0.0
            pooled = (own ** 2 + ref_std ** 2) ** 0.5
            print(f"| {m['name']} | {p['setting']} | {p['div2']:.4f} | {p['cider']:.3f} | {ref:.3f} | "
                  f"{p['cider'] - ref:+.3f} | {2 * own:.3f}; {2 * pooled:.3f} |")


if __name__ == "__main__":
    main(*sys.argv[1:])
