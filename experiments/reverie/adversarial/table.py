"""Markdown tables of the adversarial variants from their summary.json files (standard library):
  python3 experiments/reverie/adversarial/table.py v0-original v1-straight-through ...
prints the diagnostics (first and last 50 steps) and the validation curve ends."""
import json
import sys
from pathlib import Path

HERE = Path(__file__).parent


def f(x, d=2):
    return "-" if x is None else f"{x:.{d}f}"


def main(names):
    rows = [(n, json.loads((HERE / n / "summary.json").read_text())) for n in names]
    print("| variant | phase | D acc real / fake | D(fake) as fed / hard ids | D(real) | D(mismatched) | D updates/step "
          "| fake / real len p50 | fakes capped / reals over cap | D(fake) by len <=12, 13-24, 25-36 | top prob | rollout entropy "
          "| grad norm adv / CE |")
    print("|---|---|---|---|---:|---:|---:|---|---|---|---:|---:|---|")
    for n, s in rows:
        for phase, d in s["diagnostics"].items():
            print(f"| {n} | {phase.replace('_', ' ')} | {f(d['d_acc_real'])} / {f(d['d_acc_fake'])} | "
                  f"{f(d['d_fake_soft'])} / {f(d['d_fake_hard'])} | {f(d['d_real'])} | {f(d['d_mismatched'])} | "
                  f"{f(d['d_updates'], 1)} | {f(d['fake_len_p50'], 1)} / {f(d['real_len_p50'], 1)} | "
                  f"{f(d['fake_capped'], 3)} / {f(d['real_over_cap'], 3)} | {f(d['d_fake_len_1'])}, "
                  f"{f(d['d_fake_len_2'])}, {f(d['d_fake_len_3'])} | {f(d['fake_max_prob'])} | "
                  f"{f(d['entropy_rollout'])} | {f(d['grad_norm_adv'], 3)} / {f(d['grad_norm_ce'])} |")
    print()
    print("| variant | steps | wall-clock (load start -> end) | val_seen CIDEr-D at 0 / best (step) / end | length at 0 -> end | unigrams at 0 -> end |")
    print("|---|---:|---|---|---|---|")
    for n, s in rows:
        v = s["validation"]
        best = max(v, key=lambda r: r["CIDEr"])
        t = s["train_time"]
        tt = f"{t['seconds'] / 60:.1f} min ({t['load_start'].split()[0]} -> {t['load_end'].split()[0]})" if t else "stopped early"
        print(f"| {n} | {s['steps']} | {tt} | {v[0]['CIDEr']:.3f} / {best['CIDEr']:.3f} ({best['step']}) / {v[-1]['CIDEr']:.3f} | "
              f"{v[0]['length']:.1f} -> {v[-1]['length']:.1f} | {v[0]['unigrams']} -> {v[-1]['unigrams']} |")


if __name__ == "__main__":
    main(sys.argv[1:])
