"""Summarises an adversarial run's log.jsonl: the validation curve (CIDEr-D, length, unigrams,
Div-2 at every evaluation) and the per-step diagnostics averaged over the first and the last
50 steps, so the cue the discriminator used can be read off before and after training.
Usage: python3 summarize.py RUN_DIR  (writes JSON to stdout)."""
import json
import sys
from pathlib import Path

DIAG = ["d_real", "d_fake", "d_acc_real", "d_acc_fake", "d_fake_soft", "d_fake_hard",
        "d_mismatched", "d_updates", "fake_len_p10", "fake_len_p50", "fake_len_p90",
        "real_len_p50", "real_len_p90", "fake_capped", "real_over_cap", "d_fake_len_1",
        "d_fake_len_2", "d_fake_len_3", "d_fake_len_4", "fake_max_prob", "fake_eos_mass",
        "entropy_rollout", "entropy_teacher", "g_adv", "ce", "grad_norm_adv", "grad_norm_ce",
        "feature_matching"]


def mean(rows, key):
    xs = [r[key] for r in rows if isinstance(r.get(key), (int, float))]
    return round(sum(xs) / len(xs), 4) if xs else None


def main(run):
    run = Path(run)
    lines = [json.loads(l) for l in (run / "log.jsonl").read_text().splitlines() if l.strip()]
    steps = [r for r in lines if r.get("event") == "adversarial_step"]
    evals = [r for r in lines if r.get("event") == "eval" and r.get("stage") == "adversarial"]
    curve = [{"step": r["step"], "CIDEr": round(r["val_CIDEr"], 4),
              "length": round(r["val_mean_length"], 2), "unigrams": r.get("val_unigrams"),
              "div2": round(r["val_div2"], 4),
              # D's separation on the validation items (logged since issue #29).
              **{k: round(r[k], 4) for k in ("d_auc_generated", "d_auc_mismatched", "d_val_real",
                                              "d_val_generated", "d_val_mismatched") if k in r}}
             for r in evals]
    phases = {"first_50": steps[:50], "last_50": steps[-50:]}
    diag = {p: {k: mean(rows, k) for k in DIAG} for p, rows in phases.items()}
    timing = run / "train_time.json"
    out = {
        "run": run.name,
        "steps": len(steps),
        "train_time": json.loads(timing.read_text()) if timing.exists() else None,
        "validation": curve,
        "diagnostics": diag,
    }
    first, last = curve[0], curve[-1]
    out["headline"] = (f"val CIDEr {first['CIDEr']} -> {last['CIDEr']}, length {first['length']}"
                       f" -> {last['length']}, unigrams {first['unigrams']} -> {last['unigrams']};"
                       f" last 50 steps: D acc real/fake {diag['last_50']['d_acc_real']}/"
                       f"{diag['last_50']['d_acc_fake']}, D(fake) fed/hard "
                       f"{diag['last_50']['d_fake_soft']}/{diag['last_50']['d_fake_hard']}, "
                       f"fake/real len p50 {diag['last_50']['fake_len_p50']}/"
                       f"{diag['last_50']['real_len_p50']}")
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main(sys.argv[1])
